"""Frames dropped by a sustained capture of two 30 fps cameras (and a microphone).

\b
    python bench/bench_capture.py                   # 60 s of two 640x480 sources
    python bench/bench_capture.py --seconds 300 --size 1280x720

Generated frames stand in for the cameras (``synthetic:WxH@30``: released at 30 fps
on the clock, with a 4-frame driver buffer; drawn up front, as a real camera costs
the recorder nothing per frame) and a WAV file for the microphone. The capture runs
in this process through ``capture()``; the figures are read back from the log it
wrote. Baseline in the same run: JPEG-encoding the same frames flat out on one
thread with no writer, the machine's headroom beside the 60 frames/s the capture
must keep up with.
Target: no frame dropped.
"""

from __future__ import annotations

import json
import tempfile
import time
import wave
from pathlib import Path

import click
import numpy as np

from mhri_replay.core.constants import TOPIC_CAPTURE_STATS
from mhri_replay.logs.reader import SessionLog
from mhri_replay.recorders.capture import CaptureConfig, capture, synthetic_pattern
from mhri_replay.recorders.formats.video import encode_jpeg, parse_size


def encode_headroom(size: tuple[int, int], seconds: float, quality: int) -> float:
    """Frames per second one thread encodes, flat out."""
    make = synthetic_pattern(*size)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        encode_jpeg(make(n), quality)
        n += 1
    return n / (time.perf_counter() - t0)


@click.command()
@click.option("--seconds", type=float, default=60.0, show_default=True)
@click.option("--size", default="640x480", show_default=True)
@click.option("--quality", type=int, default=80, show_default=True)
def main(seconds: float, size: str, quality: int) -> None:
    w, h = parse_size(size)
    headroom = encode_headroom((w, h), 3.0, quality)
    print(
        f"baseline: one thread encodes {headroom:.0f} frames/s of {w}x{h} "
        f"(the capture needs 2 x 30 = 60, on two threads)"
    )
    with tempfile.TemporaryDirectory() as tmp:
        mic = Path(tmp) / "mic.wav"
        with wave.open(str(mic), "wb") as wav:
            wav.setnchannels(1)
            wav.setsampwidth(2)
            wav.setframerate(16000)
            wav.writeframes(np.zeros(int((seconds + 5) * 16000), "<i2").tobytes())
        out = Path(tmp) / "capture.mcap"
        src = f"synthetic:{w}x{h}@30"
        stats = capture(
            CaptureConfig(src, src, out, mic=str(mic), quality=quality, duration_s=seconds)
        )
        log = SessionLog(out)
        last = json.loads(list(log.messages([TOPIC_CAPTURE_STATS]))[-1].data)
        expected = 30 * stats.seconds
        topics = (
            ("scene", "/camera/scene/compressed"),
            ("robot_eye", "/camera/robot_eye/compressed"),
        )
        frames = {c: log.topics[t].count for c, t in topics}
        print(
            f"capture: {stats.seconds:.1f} s, frames written {frames} (30 fps would be "
            f"{expected:.0f} each), audio blocks {stats.audio_blocks}, "
            f"{out.stat().st_size / 1e6:.0f} MB"
        )
        dropped = sum(last["frames_dropped"].values())
        print(
            f"frames dropped (logged): {last['frames_dropped']}; "
            f"kept {min(frames.values()) / expected:.3f} of the frames due"
        )
        print(f"target: no frame dropped: {'met' if dropped == 0 else 'MISSED'}")


if __name__ == "__main__":
    main()
