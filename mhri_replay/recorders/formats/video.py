"""Video files in, JPEG frames with capture timestamps out (OpenCV).

A frame's time is the container's presentation time (``CAP_PROP_POS_MSEC``) shifted to
the session clock; where a container gives no usable times, the frame index over the
nominal rate. Lowering the frame rate keeps the first frame of each output period
and skips decoding the others. Decoding and JPEG encoding run in a thread per file
(OpenCV releases the GIL), so two cameras import in parallel.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mhri_replay.core.errors import InputError
from mhri_replay.core.files import descriptor_path
from mhri_replay.core.limits import (
    MAX_FPS,
    MAX_IMAGE_SIDE,
    MAX_MEDIA_BYTES,
    MAX_SESSION_S,
    finite_in,
)

Frame = tuple[int, bytes]  # (t_ns, jpeg)


@dataclass(frozen=True)
class VideoSettings:
    """How frames are re-encoded. ``None`` keeps the source's size or rate."""

    width: int | None = None
    height: int | None = None
    fps: float | None = None
    quality: int = 80
    """JPEG quality; 80 keeps faces and gaze readable at about a third of q95's bytes."""

    def __post_init__(self) -> None:
        if (self.width is None) != (self.height is None):
            raise InputError(
                "give both width and height, or neither", "--size", "e.g. --size 640x480"
            )
        if self.width is not None and not (
            16 <= self.width <= MAX_IMAGE_SIDE and 16 <= self.height <= MAX_IMAGE_SIDE
        ):
            raise InputError(
                f"size {self.width}x{self.height} is out of range",
                "--size",
                f"each side between 16 and {MAX_IMAGE_SIDE} pixels",
            )
        if self.fps is not None and not finite_in(self.fps, 1e-3, MAX_FPS):
            raise InputError(
                f"frame rate {self.fps} is out of range",
                "--fps",
                f"give a rate in (0, {MAX_FPS:.0f}]",
            )
        if not 10 <= self.quality <= 100:
            raise InputError(
                f"JPEG quality {self.quality} is out of range",
                "--quality",
                "give a value between 10 and 100",
            )


def parse_size(value: str | None, option: str = "--size") -> tuple[int, int] | None:
    """``"640x480"`` -> (640, 480); None stays None."""
    if not value:
        return None
    try:
        w, h = value.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise InputError(f"'{value}' is not WxH", option, "e.g. 640x480") from None


@dataclass(frozen=True)
class VideoInfo:
    path: Path
    width: int
    height: int
    fps: float
    frames: int

    @property
    def duration_s(self) -> float:
        return self.frames / self.fps if self.fps > 0 else 0.0


def _open(path: Path):
    import cv2

    # OpenCV opens the descriptor checked by core.files (a regular file), never the path
    # again: a path swapped for a FIFO after the check cannot hang it.
    with descriptor_path(path, "video file", MAX_MEDIA_BYTES) as name:
        cap = cv2.VideoCapture(name)
    if not cap.isOpened():
        raise InputError(
            "OpenCV cannot open this video",
            str(path),
            "convert it to mp4 (H.264 or MPEG-4) or avi (MJPEG)",
        )
    return cap


def probe(path: Path) -> VideoInfo:
    """Size, rate and frame count; counts by decoding where the container does not say."""
    import cv2

    cap = _open(path)
    try:
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        fps = cap.get(cv2.CAP_PROP_FPS) or 0.0
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if n <= 0:
            n = 0
            while cap.grab():
                n += 1
    finally:
        cap.release()
    if n == 0 or w <= 0:
        raise InputError(
            "the video has no frames OpenCV can decode",
            str(path),
            "check that the file is complete",
        )
    if not 0 < fps <= 1000:
        raise InputError(
            f"the video states no usable frame rate ({fps})",
            str(path),
            "re-mux it with a frame rate (e.g. ffmpeg -r 30)",
        )
    if w > MAX_IMAGE_SIDE or h > MAX_IMAGE_SIDE:
        raise InputError(
            f"frames of {w}x{h} are over the {MAX_IMAGE_SIDE} pixel limit a side",
            str(path),
            "give --size to re-encode smaller",
        )
    if n / fps > MAX_SESSION_S:
        raise InputError(
            f"the video claims {n / fps:.0f} s, longer than a session may last ({MAX_SESSION_S} s)",
            str(path),
            "split the recording",
        )
    return VideoInfo(path, w, h, fps, n)


def encode_jpeg(image, quality: int) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise InputError("OpenCV could not encode a frame as JPEG", "video", "check the frame size")
    return buf.tobytes()


def read_frames(info: VideoInfo, settings: VideoSettings, t0_ns: int) -> Iterator[Frame]:
    """(t_ns, jpeg) of the kept frames, in order; ``t0_ns`` is the session time of the
    video's zero."""
    import cv2

    cap = _open(info.path)
    size = (
        None
        if settings.width is None or (settings.width, settings.height) == (info.width, info.height)
        else (settings.width, settings.height)
    )
    period_ms = 1000.0 / info.fps
    out_period_ms = 1000.0 / settings.fps if settings.fps and settings.fps < info.fps else 0.0
    next_ms = 0.0
    last_ms = -1.0
    index = 0
    try:
        while cap.grab():
            pos = cap.get(cv2.CAP_PROP_POS_MSEC)
            # Times that stand still or go back are the container's, not the camera's.
            t_ms = pos if pos > last_ms and (index == 0 or pos > 0) else index * period_ms
            last_ms, index = t_ms, index + 1
            if out_period_ms:
                if t_ms + 1e-6 < next_ms:
                    continue
                while next_ms <= t_ms + 1e-6:
                    next_ms += out_period_ms
            ok, image = cap.retrieve()
            if not ok:
                break
            if size is not None:
                image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
            yield t0_ns + round(t_ms * 1e6), encode_jpeg(image, settings.quality)
    finally:
        cap.release()


def blank_frames(
    width: int, height: int, fps: float, start_ns: int, end_ns: int, quality: int = 80
) -> Iterator[Frame]:
    """Placeholder frames (mid grey) from ``start_ns`` to ``end_ns`` at ``fps``."""
    import numpy as np

    jpeg = encode_jpeg(np.full((height, width, 3), 128, np.uint8), quality)
    period_ns = 1e9 / fps
    k = 0
    while (t := start_ns + round(k * period_ns)) <= end_ns:
        yield t, jpeg
        k += 1


_END = object()


def in_thread(frames: Iterator[Frame], depth: int = 64) -> Iterator[Frame]:
    """Run a frame iterator in its own thread, ``depth`` frames ahead of the consumer.
    An exception in the thread is raised in the consumer."""
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(item: object) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            for item in frames:
                if not put(item):
                    return
            put(_END)
        except BaseException as e:  # handed to the consumer
            put(e)

    t = threading.Thread(target=work, daemon=True)
    t.start()
    try:
        while (item := q.get()) is not _END:
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        t.join(timeout=5)
