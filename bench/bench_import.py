"""Import speed: a recording of two 30 fps 640x480 cameras, audio and a transcript.

\b
    python bench/bench_import.py                    # 3 minutes (the target case)
    python bench/bench_import.py --minutes 1 --quality 90
    python bench/bench_import.py --inputs /tmp/bench_inputs   # keep the inputs, reuse them

Makes the inputs in a temporary folder (two mp4v files with a moving pattern, a
16 kHz WAV, a WebVTT transcript of an utterance every 3 s), then times
``import_session`` end to end (probing, parsing, decoding, JPEG encoding, writing,
and the reader's check of what was written). Baseline in the same run: decoding
the two files with OpenCV alone, one after the other (the floor under any import).
Target: at least 5x real time.
"""

from __future__ import annotations

import os
import tempfile
import time
import wave
from pathlib import Path

import click
import numpy as np

from mhri_replay.recorders.formats.video import VideoSettings, probe
from mhri_replay.recorders.importer import ImportSources, import_session
from mhri_replay.recorders.labelling import LabelSources

TARGET_SPEED = 5.0


def make_video(path: Path, seconds: float, fps: float, size: tuple[int, int], seed: int) -> None:
    import cv2

    # A room-like picture: smooth shading, a few objects, sensor noise, a person moving.
    w, h = size
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w]
    base = np.stack(
        [
            80 + 60 * np.sin(x / 90 + seed),
            90 + 50 * np.cos(y / 70),
            100 + 40 * np.sin((x + y) / 120),
        ],
        axis=-1,
    )  # (H, W, 3)
    for _ in range(12):
        x0, y0 = int(rng.integers(0, w - 80)), int(rng.integers(0, h - 80))
        base[y0 : y0 + 60, x0 : x0 + 80] = rng.integers(30, 220, 3)
    base = base.astype(np.uint8)
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    for k in range(round(seconds * fps)):
        frame = base.copy()
        cx = int(w / 2 + w / 4 * np.sin(k / 40))
        cv2.ellipse(frame, (cx, h // 2), (40, 90), 0, 0, 360, (60, 80, 150), -1)
        cv2.circle(frame, (cx, h // 2 - 110), 30, (150, 170, 210), -1)
        noise = rng.integers(-6, 7, (h, w, 1), dtype=np.int16)  # (H, W, 1)
        out.write(np.clip(frame + noise, 0, 255).astype(np.uint8))
    out.release()


def make_inputs(folder: Path, seconds: float) -> ImportSources:
    """The inputs in ``folder``; videos already there (of this length) are reused."""
    for name, seed in (("scene.mp4", 0), ("eye.mp4", 1)):
        if not (folder / name).exists() or abs(probe(folder / name).duration_s - seconds) > 0.1:
            make_video(folder / name, seconds, 30.0, (640, 480), seed)
    with wave.open(str(folder / "mic.wav"), "wb") as wav:
        wav.setnchannels(1)
        wav.setsampwidth(2)
        wav.setframerate(16000)
        wav.writeframes(
            (np.sin(np.arange(int(seconds * 16000)) / 8) * 3000).astype("<i2").tobytes()
        )
    cues = ["WEBVTT", ""]
    for k in range(int(seconds // 3)):
        a, b = 3 * k + 0.5, 3 * k + 2.5
        cues += [
            f"{int(a // 60):02d}:{a % 60:06.3f} --> {int(b // 60):02d}:{b % 60:06.3f}",
            f"<v {'AB'[k % 2]}>utterance {k}</v>",
            "",
        ]
    (folder / "t.vtt").write_text("\n".join(cues))
    (folder / "people.csv").write_text("id,role,name\nA,human,A\nB,human,B\nrobot,robot,R\n")
    return ImportSources(
        participants=folder / "people.csv",
        scene=folder / "scene.mp4",
        eye=folder / "eye.mp4",
        audio=folder / "mic.wav",
        labels=LabelSources(transcripts=(folder / "t.vtt",)),
        start_ns=1_700_000_000 * 10**9,
        faces=None,
    )  # import alone: bench/bench_faces.py times the faces


def decode_only(paths: list[Path]) -> int:
    import cv2

    n = 0
    for p in paths:
        cap = cv2.VideoCapture(str(p))
        while cap.read()[0]:
            n += 1
        cap.release()
    return n


@click.command()
@click.option("--minutes", type=float, default=3.0, show_default=True)
@click.option("--quality", type=int, default=80, show_default=True, help="JPEG quality.")
@click.option(
    "--inputs",
    type=click.Path(file_okay=False, path_type=Path),
    help="Keep the made inputs here and reuse them on the next run.",
)
def main(minutes: float, quality: int, inputs: Path | None) -> None:
    seconds = minutes * 60
    with tempfile.TemporaryDirectory() as tmp:
        folder = inputs or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        t = time.perf_counter()
        src = make_inputs(folder, seconds)
        src.video = VideoSettings(quality=quality)
        print(
            f"inputs: 2 x {seconds:.0f} s of 640x480 at 30 fps, audio, transcript "
            f"(made in {time.perf_counter() - t:.1f} s)"
        )
        t = time.perf_counter()
        n = decode_only([src.scene, src.eye])
        t_decode = time.perf_counter() - t
        cpu = time.process_time()
        report = import_session(src, Path(tmp) / "out.mcap")
        cpu = time.process_time() - cpu
        size = report.path.stat().st_size
        speed = seconds / report.seconds
        print(
            f"baseline, OpenCV decode only: {n} frames in {t_decode:.1f} s "
            f"({seconds / t_decode:.1f}x real time)"
        )
        print(
            f"import_session: {sum(report.frames.values())} frames, {report.audio_blocks} audio "
            f"blocks, {report.utterances} utterances, {size / 1e6:.0f} MB, in "
            f"{report.seconds:.1f} s = {speed:.1f}x real time "
            f"({report.seconds / t_decode:.2f}x the decode-only time)"
        )
        cores = os.cpu_count() or 1
        print(
            f"CPU: {cpu:.1f} s on all threads ({cpu / report.seconds:.2f} cores busy on "
            f"average; load average {os.getloadavg()[0]:.1f} on {cores} cores); with the "
            f"cores free that is {seconds * cores / cpu:.1f}x real time"
        )
        met = "met" if speed >= TARGET_SPEED else "MISSED"
        print(f"target >= {TARGET_SPEED:.0f}x real time: {met}")


if __name__ == "__main__":
    main()
