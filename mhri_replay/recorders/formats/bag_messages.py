"""A ROS message's content as a session log holds it: a camera frame as JPEG, audio as
16-bit PCM, a message's time (``formats.bag`` says which topics).

Each function checks what the message claims before it sizes anything: a raw image's
size and step against its bytes and ``MAX_IMAGE_SIDE``, a compressed image's header
before it is decoded, an audio block's bytes against ``MAX_AUDIO_BLOCK_BYTES``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mhri_replay.core.errors import InputError
from mhri_replay.core.limits import (
    MAX_AUDIO_BLOCK_BYTES,
    MAX_IMAGE_SIDE,
)

COMPRESSED_IMAGE = "sensor_msgs/CompressedImage"


RAW_IMAGE = "sensor_msgs/Image"


IMAGE_TYPES = (COMPRESSED_IMAGE, RAW_IMAGE)


STRING = "std_msgs/String"


LIVE_SPEECH = "hri_msgs/LiveSpeech"


FACE_ROI = "hri_msgs/NormalizedRegionOfInterest2D"


AUDIO_DATA = "audio_common_msgs/AudioData"


AUDIO_STAMPED = "audio_common_msgs/AudioDataStamped"


AUDIO_INFO = "audio_common_msgs/AudioInfo"


# audio_common's ROS 2 rewrite (mgonzs13/audio_common): the samples and their format in
# each message (audio.info.format: PyAudio's constants; audio.audio_data: a typed array)
AUDIO_STAMPED_V2 = "audio_common_msgs/AudioStamped"


AUDIO_TYPES = (AUDIO_DATA, AUDIO_STAMPED, AUDIO_STAMPED_V2)


PA_FORMATS = {
    1: "float32_data",
    2: "int32_data",
    8: "int16_data",
    16: "int8_data",
    32: "uint8_data",
}  # paFloat32, paInt32, paInt16, paInt8, paUInt8


SPEECH_TYPES = (LIVE_SPEECH, STRING)


# sensor_msgs/Image encodings read: (channels, bytes a channel, OpenCV's order)
RAW_ENCODINGS = {
    "rgb8": (3, 1, "rgb"),
    "bgr8": (3, 1, "bgr"),
    "rgba8": (4, 1, "rgba"),
    "bgra8": (4, 1, "bgra"),
    "mono8": (1, 1, "mono"),
    "8UC1": (1, 1, "mono"),
    "8UC3": (3, 1, "bgr"),
    "mono16": (1, 2, "mono"),
    "16UC1": (1, 2, "mono"),
}


def stamp_ns(msg: Any, received_ns: int) -> int:
    """A message's header stamp in ns, else (no header, or an unset stamp) its receive time."""
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return received_ns
    t = int(stamp.sec) * 1_000_000_000 + int(getattr(stamp, "nanosec", 0))
    return t if t > 0 else received_ns


def image_kind(msgtype: str, msg: Any, where: str) -> str:
    """ "jpeg", "png" or a RAW_ENCODINGS key; an unknown encoding is refused."""
    if msgtype == RAW_IMAGE:
        if msg.encoding not in RAW_ENCODINGS:
            raise InputError(
                f"unknown image encoding '{msg.encoding}'",
                where,
                f"sensor_msgs/Image encodings read: {', '.join(RAW_ENCODINGS)}; "
                "or record the camera's compressed topic",
            )
        return msg.encoding
    fmt = str(msg.format).lower()
    data = bytes(msg.data[:8])
    if "compresseddepth" in fmt:
        raise InputError(
            f"unknown image encoding '{msg.format}' (a depth image)",
            where,
            "give a colour camera's topic: sensor_msgs/CompressedImage JPEG or "
            "PNG, or sensor_msgs/Image",
        )
    if "jpeg" in fmt or "jpg" in fmt or (not fmt and data[:2] == b"\xff\xd8"):
        return "jpeg"
    if "png" in fmt or (not fmt and data[:4] == b"\x89PNG"):
        return "png"
    raise InputError(
        f"unknown image encoding '{msg.format}'",
        where,
        "sensor_msgs/CompressedImage is read as JPEG or PNG; re-record with "
        "image_transport's compressed (not theora or h264) plugin",
    )


def raw_size(msg: Any, where: str) -> tuple[int, int]:
    """A raw image's stated size, checked against the bytes it carries."""
    w, h, step = int(msg.width), int(msg.height), int(msg.step)
    if not (0 < w <= MAX_IMAGE_SIDE and 0 < h <= MAX_IMAGE_SIDE):
        raise InputError(
            f"an image of {w}x{h} pixels, over the limit of {MAX_IMAGE_SIDE} a side (or empty)",
            where,
            "see docs/log-format.md, 'Limits'",
        )
    channels, width, _ = RAW_ENCODINGS[msg.encoding]
    if step < w * channels * width or len(msg.data) < step * h:
        raise InputError(
            f"a {w}x{h} {msg.encoding} image of {len(msg.data)} bytes (step {step})"
            ": fewer than its size needs",
            where,
            "the message is damaged",
        )
    return w, h


def jpeg_of(kind: str, msg: Any, size: tuple[int, int] | None, quality: int) -> bytes:
    """One frame as the log's JPEG; a JPEG is kept byte for byte unless it is resized."""
    import cv2

    from mhri_replay.recorders.formats.video import encode_jpeg

    if kind == "jpeg" and size is None:
        return bytes(msg.data)
    if kind in ("jpeg", "png"):
        image = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise InputError(
                f"a {kind} frame that OpenCV cannot decode", "bag", "the message is damaged"
            )
    else:
        channels, width, order = RAW_ENCODINGS[kind]
        dtype = (
            np.dtype(">u2" if width == 2 and msg.is_bigendian else "<u2")
            if width == 2
            else np.dtype(np.uint8)
        )
        rows = np.frombuffer(msg.data, np.uint8)[: msg.step * msg.height].reshape(
            msg.height, msg.step
        )
        px = rows[:, : msg.width * channels * width].copy().view(dtype)
        image = px.reshape(msg.height, msg.width, channels)
        if width == 2:
            image = (image >> 8).astype(np.uint8)
        conv = {
            "rgb": cv2.COLOR_RGB2BGR,
            "rgba": cv2.COLOR_RGBA2BGR,
            "bgra": cv2.COLOR_BGRA2BGR,
            "mono": cv2.COLOR_GRAY2BGR,
        }.get(order)
        image = cv2.cvtColor(image, conv) if conv is not None else image
    if size is not None and (image.shape[1], image.shape[0]) != size:
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return encode_jpeg(image, quality)


def check_compressed(msg: Any, where: str) -> tuple[int, int]:
    from mhri_replay.core.errors import LogError
    from mhri_replay.logs.reader import check_image, image_size

    data = bytes(msg.data)
    try:
        check_image(data, where)
    except LogError as e:
        raise InputError(e.what, where, "the message is damaged") from None
    size = image_size(data)
    assert size is not None  # checked
    return size


def audio_stamped_samples(msg: Any, where: str) -> Any:
    """An AudioStamped message's samples: the array its format names, bounded."""
    fmt = int(msg.audio.info.format)
    if fmt not in PA_FORMATS:
        raise InputError(
            f"audio format {fmt} (PyAudio's constants) is not read",
            where,
            "record paInt16 (8), paFloat32 (1), paInt32 (2), paInt8 (16) or paUInt8 (32)",
        )
    data = getattr(msg.audio.audio_data, PA_FORMATS[fmt])
    check_block(len(data) * data.itemsize, 1, where)
    return data


def pcm_s16(msgtype: str, msg: Any, where: str) -> bytes:
    """An audio message's samples as little-endian 16-bit PCM (the log's ``pcm-s16``)."""
    if msgtype == AUDIO_DATA:
        return bytes(msg.data)
    if msgtype == AUDIO_STAMPED:
        return bytes(msg.audio.data)
    x = audio_stamped_samples(msg, where)
    if x.dtype == np.float32:
        return (np.clip(np.nan_to_num(x), -1.0, 1.0) * 32767).astype("<i2").tobytes()
    if x.dtype == np.int32:
        return (x >> 16).astype("<i2").tobytes()
    if x.dtype == np.int8:
        return (x.astype(np.int16) << 8).astype("<i2").tobytes()
    if x.dtype == np.uint8:
        return ((x.astype(np.int16) - 128) << 8).astype("<i2").tobytes()
    return x.astype("<i2").tobytes()


def check_block(n: int, frame: int, where: str) -> None:
    if n > MAX_AUDIO_BLOCK_BYTES:
        raise InputError(
            f"an audio block of {n:,} bytes, over the {MAX_AUDIO_BLOCK_BYTES:,} byte limit",
            where,
            "see docs/log-format.md, 'Limits'",
        )
    if n % frame:
        raise InputError(
            f"an audio block of {n} bytes is not whole 16-bit frames of the AudioInfo's channels",
            where,
            "check the audio topic's AudioInfo",
        )
