"""A camera's frames as an H.264 stream for Rerun's ``VideoStream``.

A log holds a JPEG a frame; logged as they are, a 640x480 capture at 30 fps makes a
recording twice the size of its log, which a web viewer downloads and decodes frame
by frame before it shows anything. Encoded as one H.264 stream a camera (libx264
through PyAV, whose wheels carry the codec, as LeRobot encodes its datasets' cameras),
the recording is a fraction of the log, and the viewer decodes it with the browser's
own video decoder (WebCodecs) or, natively, with FFmpeg.

``--cameras auto`` (the default) encodes cameras of 320 x 240 and larger; smaller
frames stay the log's JPEGs (``camera_format``).

Each frame becomes one sample at its own time on the timelines: the encoder runs
with no delay and no B-frames (``tune=zerolatency``; Rerun's video streams do not
take B-frames), so a frame goes in and its packet comes out, and seeking to a time
shows that frame. A key frame every ``KEYFRAME_S`` seconds bounds what the viewer
decodes to seek. Frames of a size other than the stream's first (a camera that
changed its size) are scaled to it; odd sizes are padded to even ones, as 4:2:0
chroma needs.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from mhri_replay.core.errors import LogError
from mhri_replay.core.limits import MAX_VIDEO_PIXELS
from mhri_replay.logs.reader import image_size

CAMERA_FORMATS = ("auto", "video", "jpeg")  # how a recording holds the cameras (--cameras)
# "auto": H.264 for frames of at least this many pixels (320 x 240), the log's JPEGs below.
# A 640 x 480 capture's JPEGs make a recording 2.2 times its log, which a viewer is slow to
# open. The simulator's 160 x 120 frames make one 0.76 times its log; encoded, the sample
# took longer to replay (11.3 s against 9.2 s at load 14) and its cameras showed later in
# the web viewer (+48.0 s after the viewer's own start against +16.6 s as JPEG, load 13:
# bench/bench_first_picture.py --parts 3), so they stay JPEG.
AUTO_VIDEO_PIXELS = 320 * 240


def camera_format(cameras: str, width: int, height: int) -> str:
    """What ``--cameras`` gives a camera of this frame size: "video" or "jpeg"."""
    if cameras != "auto":
        return cameras
    return "video" if AUTO_VIDEO_PIXELS <= width * height <= MAX_VIDEO_PIXELS else "jpeg"


KEYFRAME_S = 2.0  # seconds between key frames: what a seek decodes at most
CRF = 28  # x264's constant quality: 23 is its default, 28 is smaller and still clear
PRESET = "veryfast"  # of x264's: speed against size; ultrafast doubles the size


@dataclass
class Sample:
    t_ns: int  # the frame's capture time
    data: bytes  # the H.264 access unit (Annex B)
    keyframe: bool


def _decode(data: bytes, where: str) -> np.ndarray:
    import cv2

    size = image_size(data)  # the header's, before a pixel is decoded
    if size is not None and size[0] * size[1] > MAX_VIDEO_PIXELS:
        raise LogError(
            f"a camera frame of {size[0]}x{size[1]} is over the "
            f"{MAX_VIDEO_PIXELS:,} pixels a video stream is encoded at",
            where,
            "replay with --cameras jpeg to pass the frames through as logged",
        )

    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    except cv2.error:
        img = None
    if img is None:
        raise LogError(
            "a camera frame is not a readable image",
            where,
            "replay with --cameras jpeg to pass the frames through as logged",
        )
    return img  # (H, W, 3) BGR


class H264Stream:
    """One camera's encoder; ``encode`` takes frames (time, JPEG bytes) and gives their
    samples, one a frame, in order."""

    def __init__(self, fps: float, where: str):
        self.fps = fps if fps and 0 < fps <= 1000 else 30.0
        self.where = where
        self.ctx = None
        self.size: tuple[int, int] | None = None  # (width, height) of the stream
        self.frames = 0

    def _open(self, width: int, height: int) -> None:
        import av

        self.size = (width + width % 2, height + height % 2)
        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height = self.size
        ctx.pix_fmt = "yuv420p"
        ctx.framerate = Fraction(self.fps).limit_denominator(1000)
        ctx.time_base = 1 / ctx.framerate  # pts: frame numbers (the times go to Rerun)
        ctx.max_b_frames = 0
        keyint = max(1, round(KEYFRAME_S * self.fps))
        ctx.options = {
            "preset": PRESET,
            "tune": "zerolatency",
            "crf": str(CRF),
            "x264-params": f"keyint={keyint}:min-keyint={keyint}:scenecut=0"
            ":repeat-headers=1:threads=1",
        }
        ctx.open()
        self.ctx = ctx

    def _frame(self, img: np.ndarray):
        import av
        import cv2

        h, w = img.shape[:2]
        if self.size is None:
            self._open(w, h)
        sw, sh = self.size
        if (w, h) != (sw, sh):
            if (w + w % 2, h + h % 2) == (sw, sh):  # odd: pad a row or column
                img = cv2.copyMakeBorder(img, 0, sh - h, 0, sw - w, cv2.BORDER_REPLICATE)
            else:
                img = cv2.resize(img, (sw, sh), interpolation=cv2.INTER_AREA)
        return av.VideoFrame.from_ndarray(img, format="bgr24")

    def encode(self, frames: Sequence[tuple[int, bytes]]) -> Iterator[Sample]:
        for t_ns, data in frames:
            img = _decode(data, self.where)  # its size checked by the header first
            import av

            try:
                frame = self._frame(img)
                frame.pts = self.frames
                self.frames += 1
                packets = self.ctx.encode(frame)
            except av.FFmpegError as e:
                raise LogError(
                    f"the H.264 encoder cannot take a frame ({type(e).__name__})",
                    self.where,
                    "replay with --cameras jpeg",
                ) from None
            if len(packets) != 1:  # zerolatency: one packet a frame, at once
                raise LogError(
                    f"the encoder gave {len(packets)} packets for a frame",
                    self.where,
                    "replay with --cameras jpeg",
                )
            yield Sample(t_ns, bytes(packets[0]), bool(packets[0].is_keyframe))
