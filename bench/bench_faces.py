"""Faces speed: two 640x480 30 fps cameras of real faces, against decoding alone.

\b
    python bench/bench_faces.py                 # 30 s of video (the target case)
    python bench/bench_faces.py --seconds 60 --rate 8

Makes the inputs in a temporary folder: the real clip
tests/data/real/faces/two_people_head_pose.gif (two people turning their heads)
scaled to 640x360 on a 640x480 frame, played forth and back at 30 fps, as two mp4v
files. Then, in the same run:

- import without faces (``--no-faces``), and decoding alone: every JPEG frame of that
  log decoded by OpenCV (the floor under any pass over the frames);
- the faces pass over the log (``find_faces``: key frames decoded and detected, one
  camera after the other, tracks linked, assigned, interpolated to every frame);
- import with faces (what ``record import`` does by default on real video).

Targets: the faces pass at least 5x real time, import with faces at least 3x. The CPU
time (all threads) is printed beside the wall time.

``--sweep`` first runs the detector alone on every frame of the real clip at several
detection sizes and score thresholds: frames with both faces found, and frames a
second (how the defaults were chosen).

``--faults`` first measures, on every frame of the real clip at the default settings,
the faults the simulator gives its faces topics (docs/simulator.md, 'Faces topics'):
missed detections, detections beyond the two faces, the jitter of the boxes and of
the five landmarks (the second difference over three frames, which removes smooth
motion, divided by sqrt(6), as a share of the box height) and the scores.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import click
import numpy as np

from mhri_replay.logs.reader import SessionLog
from mhri_replay.recorders.face_detector import DetectorSettings
from mhri_replay.recorders.face_tracks import TrackSettings
from mhri_replay.recorders.faces_pass import FaceSettings, find_faces
from mhri_replay.recorders.importer import ImportSources, import_session
from mhri_replay.recorders.labelling import LabelSources

GIF = (
    Path(__file__).resolve().parents[1]
    / "tests"
    / "data"
    / "real"
    / "faces"
    / "two_people_head_pose.gif"
)
FACES_TARGET, IMPORT_TARGET = 5.0, 3.0


def make_video(path: Path, seconds: float) -> None:
    import cv2

    cap = cv2.VideoCapture(str(GIF))
    clip = []
    while (ok := cap.read())[0]:
        canvas = np.zeros((480, 640, 3), np.uint8)  # (H, W, 3)
        canvas[60:420] = cv2.resize(ok[1], (640, 360), interpolation=cv2.INTER_LINEAR)
        clip.append(canvas)
    cap.release()
    order = clip + clip[::-1]  # forth and back: the heads move without jumps
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (640, 480))
    for k in range(round(seconds * 30)):
        out.write(order[int(k * 12.5 / 30) % len(order)])  # the clip's own 12.5 fps
    out.release()


def run_sweep() -> None:
    import cv2

    cap = cv2.VideoCapture(str(GIF))
    frames = []
    while (ok := cap.read())[0]:
        frames.append(ok[1])
    cap.release()
    print(f"detector alone on {GIF.name} ({len(frames)} frames, 480x270):")
    for side in (240, 320, 400, 480):
        for score in (0.5, 0.6):
            from mhri_replay.recorders.face_detector import FaceDetector

            det = FaceDetector(DetectorSettings(side=side, min_score=score))
            found, secs = timed(lambda d=det: [len(d.detect(f)[0]) for f in frames])
            print(
                f"  side {side:3d} px, score >= {score}: both faces in "
                f"{sum(n >= 2 for n in found):2d} of {len(frames)}, more than two in "
                f"{sum(n > 2 for n in found)}, {len(frames) / secs:5.1f} frames/s"
            )


def run_faults() -> None:
    import cv2

    from mhri_replay.recorders.face_detector import FaceDetector

    cap = cv2.VideoCapture(str(GIF))
    frames = []
    while (ok := cap.read())[0]:
        frames.append(ok[1])
    cap.release()
    det = FaceDetector()
    found = [det.detect(f) for f in frames]
    n = [len(b) for b, _, _ in found]
    print(
        f"faults on {GIF.name} ({len(frames)} frames, detection on each): missed "
        f"{sum(max(0, 2 - k) for k in n)} of {2 * len(frames)}, extra detections "
        f"{sum(max(0, k - 2) for k in n)}"
    )
    for side, who in ((0, "left (woman)"), (1, "right (man)")):
        rows = []
        for boxes, scores, points in found:
            if len(boxes) < 2:
                continue
            k = np.argsort(boxes[:, 0])[side]
            rows.append(np.r_[boxes[k], scores[k], points[k]])
        a = np.array(rows)
        jitter = (a[:-2] - 2 * a[1:-1] + a[2:]).std(0) / np.sqrt(6) / a[:, 3].mean()
        print(
            f"  {who}: box jitter x, y, w, h "
            + ", ".join(f"{100 * v:.1f} %" for v in jitter[:4])
            + f"; landmarks {100 * jitter[5:].mean():.1f} %; score {a[:, 4].min():.2f}-"
            f"{a[:, 4].max():.2f} (mean {a[:, 4].mean():.2f})"
        )


CPU = {}  # name -> CPU seconds of this process (all threads) of the last timed run


def timed(fn, name: str = ""):
    """(result, wall seconds); the CPU seconds go to CPU[name]: on a shared machine the
    wall time depends on the others' load, the CPU time much less."""
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    CPU[name] = time.process_time() - c
    return out, time.perf_counter() - t


def decode_all(log: SessionLog) -> int:
    import cv2

    n = 0
    for frame in log.frames():
        cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_COLOR)
        n += 1
    return n


@click.command()
@click.option("--seconds", type=float, default=30.0, show_default=True)
@click.option(
    "--rate",
    type=float,
    default=TrackSettings.rate_hz,
    show_default=True,
    help="Key frames a second.",
)
@click.option("--side", type=int, default=DetectorSettings.side, show_default=True)
@click.option("--sweep", is_flag=True, help="First the detector alone on the real clip.")
@click.option(
    "--faults",
    is_flag=True,
    help="First the faults of the detector on the real clip (the simulator's rates).",
)
def main(seconds: float, rate: float, side: int, sweep: bool, faults: bool) -> None:
    if faults:
        run_faults()
    if sweep:
        run_sweep()
    settings = FaceSettings(DetectorSettings(side=side), TrackSettings(rate_hz=rate))
    with tempfile.TemporaryDirectory(prefix="bench-faces-") as tmp:
        folder = Path(tmp)
        for name in ("scene.mp4", "eye.mp4"):
            make_video(folder / name, seconds)
        (folder / "people.csv").write_text("id,role\nA,human\nB,human\nrobot,robot\n")
        (folder / "t.vtt").write_text("WEBVTT\n\n00:00:01.000 --> 00:00:03.000\n<v A>Hello.\n")

        def sources(faces: FaceSettings | None) -> ImportSources:
            return ImportSources(
                participants=folder / "people.csv",
                scene=folder / "scene.mp4",
                eye=folder / "eye.mp4",
                labels=LabelSources(transcripts=(folder / "t.vtt",)),
                faces=faces,
            )

        plain, t_plain = timed(
            lambda: import_session(sources(None), folder / "plain.mcap"), "plain"
        )
        log = SessionLog(plain.path)
        n, t_decode = timed(lambda: decode_all(log), "decode")
        found, t_faces = timed(lambda: find_faces(log, settings), "faces")
        with_faces, t_import = timed(
            lambda: import_session(sources(settings), folder / "faces.mcap"), "import"
        )
        dur = log.duration_s
        keys = sum(cf.keyframes for cf in found)
        both = [sum(len(b) >= 2 for _, b in cf.frames()) / len(cf.times) for cf in found]
        print(
            f"{dur:.1f} s of two 640x480 30 fps cameras ({n} frames); faces: key frames "
            f"at {rate:g} Hz ({keys} detected), detection side {side} px"
        )
        rows = (
            ("decoding alone", t_decode, "decode", ""),
            (
                "faces pass",
                t_faces,
                "faces",
                f"  {t_faces / t_decode:.1f}x decoding alone; target >= {FACES_TARGET:g}x; "
                f"both faces in {100 * min(both):.0f} % of the frames",
            ),
            ("import without faces", t_plain, "plain", ""),
            (
                "import with faces",
                t_import,
                "import",
                f"  {t_import / t_plain:.2f}x import without; target >= {IMPORT_TARGET:g}x",
            ),
        )
        print(f"  {'':22} {'wall s':>7} {'x real time':>12} {'CPU s':>7} {'x real time':>12}")
        for name, wall, key, note in rows:
            print(
                f"  {name:22} {wall:7.2f} {dur / wall:12.1f} {CPU[key]:7.2f} "
                f"{dur / CPU[key]:12.1f}{note}"
            )
        print(f"  {with_faces.faces}")
        print(
            "  load average (1, 5, 15 min) at the end: "
            + ", ".join(f"{v:.1f}" for v in os.getloadavg())
            + f" on {os.cpu_count()} cores"
        )


if __name__ == "__main__":
    main()
