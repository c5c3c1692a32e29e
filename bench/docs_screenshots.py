"""The screenshots of the README, from files in the repository, at 1400x900.

    python bench/docs_screenshots.py                 # all five, into docs/
    python bench/docs_screenshots.py --only clip --settle 90

- ``sample``: docs/replay.png, the replay of mhri_replay/sample_logs/task_01.mcap.
- ``clip``: docs/faces.png, the real clip tests/data/real/faces/two_people_head_pose.gif
  imported as both cameras with the pyannote sample's audio and the transcript and
  annotations of docs/examples/ (clip_people.csv, clip.vtt, clip_table.csv).
- ``capture``: docs/transcribed-replay.png, a capture of the pyannote sample with
  synthetic cameras after ``record transcribe``.
- ``diff``: docs/diff.png, ``diff --model default --model rule:gaze --model rule:text``
  on the sample.
- ``failures``: docs/failures.png, ``failures mhri_replay/sample_logs --save --top 5``
  stepped to its second failure.

Each is taken in the system chromium (Playwright) after ``--settle`` seconds, with the
time cursor put on an utterance (``viz.screenshot --at``) so that its card shows the
response decision (the failures: on the second step of its ``failure`` timeline), then
saved with a palette of 256 colours (a quarter of the size; the viewer's flat colours
keep). The viewer on a software rasteriser takes minutes to load the
3-minute sample on a loaded machine: give it --settle to match. The date and the load
average are printed beside each.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
REAL = REPO / "tests" / "data" / "real"
EXAMPLES = REPO / "docs" / "examples"
GIF = REAL / "faces" / "two_people_head_pose.gif"
WAV = REAL / "pyannote_sample.wav"


def _mhri(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "mhri_replay", *args], check=True, cwd=REPO)


def sample(tmp: Path) -> tuple[Path, float | str]:
    out = tmp / "sample.rrd"
    _mhri(str(REPO / "mhri_replay" / "sample_logs" / "task_01.mcap"), "--save", str(out))
    return out, 41.8  # just after u007, B asks the robot (answered: B)


def clip(tmp: Path) -> tuple[Path, float]:
    log, out = tmp / "clip.mcap", tmp / "clip.rrd"
    _mhri(
        "record",
        "import",
        "-p",
        str(EXAMPLES / "clip_people.csv"),
        "--scene",
        str(GIF),
        "--eye",
        str(GIF),
        "-t",
        str(EXAMPLES / "clip.vtt"),
        "-a",
        str(EXAMPLES / "clip_table.csv"),
        "--audio",
        str(WAV),
        "-o",
        str(log),
    )
    _mhri(str(log), "--save", str(out))
    return out, 3.1  # B asks the robot: its card


def capture(tmp: Path) -> tuple[Path, float]:
    cap, tr, out = tmp / "cap.mcap", tmp / "tr.mcap", tmp / "tr.rrd"
    _mhri(
        "record",
        "capture",
        "--scene",
        "synthetic:64x48@5",
        "--eye",
        "synthetic:64x48@5",
        "--mic",
        str(WAV),
        "--duration",
        "31",
        "-o",
        str(cap),
    )
    _mhri("record", "transcribe", str(cap), "-o", str(tr))
    _mhri(str(tr), "--save", str(out))
    return out, 12.0


def diff(tmp: Path) -> tuple[Path, float]:
    out = tmp / "diff.rrd"
    _mhri(
        "diff",
        "--model",
        "default",
        "--model",
        "rule:gaze",
        "--model",
        "rule:text",
        str(REPO / "mhri_replay" / "sample_logs" / "task_01.mcap"),
        "--save",
        str(out),
    )
    return out, 41.8  # u007: the three agree on B; the cards show it


def failures(tmp: Path) -> tuple[Path, str]:
    out = tmp / "worst.rrd"
    _mhri(
        "failures",
        str(REPO / "mhri_replay" / "sample_logs"),
        "--save",
        str(out),
        "--top",
        "5",
        "--workers",
        "0",
    )
    return out, "2"  # the second failure, a step of the failure timeline


SHOTS = {
    "sample": (sample, "replay.png"),
    "clip": (clip, "faces.png"),
    "capture": (capture, "transcribed-replay.png"),
    "diff": (diff, "diff.png"),
    "failures": (failures, "failures.png"),
}


def small_png(path: Path) -> None:
    """Rewrite ``path`` with a palette of 256 colours (Pillow's median cut)."""
    from PIL import Image

    with Image.open(path) as img:
        small = img.convert("RGB").quantize(colors=256)
    small.save(path, optimize=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", choices=sorted(SHOTS))
    ap.add_argument(
        "--settle", type=float, default=240.0, help="seconds to let the viewer load each recording"
    )
    ap.add_argument("--out", type=Path, default=REPO / "docs")
    args = ap.parse_args()
    sys.path.insert(0, str(REPO))
    from mhri_replay.viz.screenshot import screenshot

    with tempfile.TemporaryDirectory(prefix="docs-shots-") as tmp:
        for name in args.only or SHOTS:
            make, png = SHOTS[name]
            t = time.perf_counter()
            rrd, at_s = make(Path(tmp))
            path = screenshot(rrd, args.out / png, (1400, 900), args.settle, at_s)
            small_png(path)
            print(
                f"{name}: {path} at {at_s}, {path.stat().st_size / 1e3:.0f} kB, "
                f"{time.perf_counter() - t:.0f} s, "
                f"{datetime.now(timezone.utc).isoformat(timespec='seconds')}, "
                f"load {os.getloadavg()[0]:.1f}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
