"""Real video does no harm: the model on the 29 real mpgt conversations with placeholder
video and with a real two-person clip as both cameras.

    python bench/bench_real_faces.py [--model mhri_replay/models/default.pt] [--out DIR]

The conversations (tests/data/real/mpgt/, the dialogue format of docs/import.md, the
response from who speaks next) are imported twice:
- with placeholder video (``record import --blank-video``), as bench_real_dialogues.py;
- with the real clip tests/data/real/faces/two_people_head_pose.gif played forwards and
  backwards (the heads move without jumps) to the longest conversation's length as both
  cameras, the faces found and assigned to the two people by the faces pass. The clip
  says nothing about who is addressed, so the decisions should barely move.
The faces pass over the long clip is the slow part: it runs once (``record import`` of
one conversation with the clip), and each conversation's transcript is put onto a copy
of that log with ``record annotate`` (every other message copied byte for byte, the
face topics included).

Prints, for each video and with the transcript's speaker known and hidden, the exact
response accuracy and the share of the human turns the model answers (the truth's
share beside them), and checks the targets: with real video, accuracy at least the
placeholder's minus 1 point and the share answered within 5 points of it.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from mhri_replay.cli import main as cli

ROOT = Path(__file__).resolve().parents[1]
MPGT = ROOT / "tests" / "data" / "real" / "mpgt"
GIF = ROOT / "tests" / "data" / "real" / "faces" / "two_people_head_pose.gif"
PEOPLE = "id,role,name,aliases\nA,human,,LP;LC\nB,human,,RP;RC\nrobot,robot,ARI,\n"
TURN_S = 3.0  # a dialogue turn and its gap (docs/import.md): 2.5 s + 0.5 s
ACCURACY_MARGIN, SHARE_MARGIN = 1.0, 5.0


def run(args: list[str]) -> None:
    rc = cli(args)
    if rc:
        raise SystemExit(f"failed ({rc}): mhri-replay {' '.join(args)}")


def make_video(path: Path, seconds: float) -> None:
    """The clip at its own 12.5 frames a second, forwards and backwards, ``seconds`` long."""
    import cv2

    cap = cv2.VideoCapture(str(GIF))
    clip = []
    while (ok := cap.read())[0]:
        clip.append(ok[1])
    cap.release()
    order = clip + clip[::-1]
    h, w = clip[0].shape[:2]
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 12.5, (w, h))
    for k in range(round(seconds * 12.5)):
        out.write(order[k % len(order)])
    out.release()


def import_both(root: Path) -> tuple[Path, Path, float]:
    """The placeholder and the real-video logs of every conversation; the faces pass's
    seconds."""
    people = root / "people.csv"
    people.write_text(PEOPLE)
    convos = sorted(MPGT.glob("convo*.txt"), key=lambda f: int(f.stem[5:]))
    longest = max(sum(1 for line in f.read_text().splitlines() if ":" in line) for f in convos)
    video = root / "long.mp4"
    if not video.is_file():
        make_video(video, longest * TURN_S + 10)
    blank, real = root / "placeholder", root / "real"
    base = root / "base.mcap"
    t = time.perf_counter()
    if not base.is_file():  # kept in --out: a second run reuses the faces pass
        run(
            [
                "record",
                "import",
                "-p",
                str(people),
                "--scene",
                str(video),
                "--eye",
                str(video),
                "-t",
                str(convos[0]),
                "--respond-from-next-turn",
                "--force",
                "-o",
                str(base),
            ]
        )
    faces_s = time.perf_counter() - t
    for f in convos:
        run(
            [
                "record",
                "import",
                "-p",
                str(people),
                "--blank-video",
                "64x48@1",
                "-t",
                str(f),
                "--respond-from-next-turn",
                "--force",
                "-o",
                str(blank / f"{f.stem}.mcap"),
            ]
        )
        run(
            [
                "record",
                "annotate",
                str(base),
                "-p",
                str(people),
                "-t",
                str(f),
                "--respond-from-next-turn",
                "--force",
                "-o",
                str(real / f"{f.stem}.mcap"),
            ]
        )
    return blank, real, faces_s


def scores(model: str | None, logs: Path, hidden: bool) -> dict[str, float]:
    from mhri_replay.engine.evaluate import evaluate_logs
    from mhri_replay.model.checkpoint import load_checkpoint

    lm = load_checkpoint(model)
    df, _ = evaluate_logs(lm, [str(logs)], hide_speaker=hidden)
    rows = df[(df.method == lm.name) & df.scored]
    return {
        "n": len(rows),
        "AC": 100 * float(rows.correct.mean()),
        "answered": 100 * float((rows.response_pred != "none").mean()),
        "truth answered": 100 * float((rows.response_true != "none").mean()),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=None, help="default: the shipped model")
    ap.add_argument("--out", default=None, help="keep the logs here")
    args = ap.parse_args()
    root = Path(args.out or tempfile.mkdtemp(prefix="mpgt-faces-"))
    root.mkdir(parents=True, exist_ok=True)
    blank, real, faces_s = import_both(root)
    print(f"faces pass over the looped clip (both cameras): {faces_s:.0f} s")
    ok = True
    for hidden in (False, True):
        got = {
            name: scores(args.model, logs, hidden)
            for name, logs in (("placeholder", blank), ("real faces", real))
        }
        print(
            f"\nspeaker {'hidden' if hidden else 'from the transcript'}, "
            f"{got['placeholder']['n']} human turns of 29 conversations"
        )
        print(f"{'video':14s}{'AC':>10s}{'answered':>12s}")
        for name, s in got.items():
            print(f"{name:14s}{s['AC']:9.1f}%{s['answered']:11.1f}%")
        print(f"{'truth':14s}{'':10s}{got['placeholder']['truth answered']:11.1f}%")
        d_ac = got["real faces"]["AC"] - got["placeholder"]["AC"]
        d_share = got["real faces"]["answered"] - got["placeholder"]["answered"]
        met = d_ac >= -ACCURACY_MARGIN and abs(d_share) <= SHARE_MARGIN
        ok &= met
        print(
            f"real - placeholder: AC {d_ac:+.1f} points (target >= -{ACCURACY_MARGIN:.0f}), "
            f"answered {d_share:+.1f} points (target within {SHARE_MARGIN:.0f}): "
            f"{'met' if met else 'NOT met'}"
        )
    print(f"\nlogs in {root}")
    raise SystemExit(0 if ok else 1)


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
