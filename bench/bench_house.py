"""The same results before and after a change that should change none: digests of Table I,
the per-utterance predictions, the trained weights and a replay read back.

    python bench/bench_house.py --out /tmp/before [--work /tmp/house]
    python bench/bench_house.py --out /tmp/after --compare /tmp/before

On a fixed simulated corpus (12 sessions, seed 7; and 6 sessions with a microphone, seed
8) it runs, each as the command line does, with one thread:

- ``train``: 3-fold CV (Table I, its predictions) and the final model, for the wide path
  with early stopping (``recipe``), without them (``plain``), and, on the corpus with a
  microphone, frames through the CNN, head crops, mouth and audio cues (``pixels``);
- ``eval`` of each trained model on its corpus (the per-utterance predictions);
- the replay of ``mhri_replay/sample_logs/task_01.mcap`` with the shipped model and with
  the ``pixels`` model, saved and read back with Rerun's reader (``rerun.chunk``).

Each result is reduced to a SHA-256 of its content, times left out (model ms, seconds,
the recording's log time, start time and row ids); Table I's rows are printed in full.
With --compare, the digests are set beside those of the earlier run, and the exit code
is 1 when one differs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "mhri_replay" / "sample_logs" / "task_01.mcap"
MIC = REPO / "tests" / "data" / "real" / "pyannote_sample.wav"
TIMED = ("ms", "seconds", "wall")
COMMON = ["--seed", "3", "--threads", "1", "--no-progress", "--folds", "3"]


def mhri(*args: str) -> float:
    """Runs one command line in its own process (one thread); returns its wall seconds."""
    t0 = time.perf_counter()
    env = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    import os

    proc = subprocess.run(
        [sys.executable, "-m", "mhri_replay", *args],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
    )
    if proc.returncode:
        raise SystemExit(
            f"failed ({proc.returncode}): mhri-replay {' '.join(args)}\n"
            f"{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
        )
    return time.perf_counter() - t0


def sha(data: str | bytes) -> str:
    return hashlib.sha256(data.encode() if isinstance(data, str) else data).hexdigest()[:16]


def untimed(value):
    if isinstance(value, dict):
        return {k: untimed(v) for k, v in value.items() if not any(t in k for t in TIMED)}
    if isinstance(value, list):
        return [untimed(v) for v in value]
    return value


def table_digest(path: Path) -> tuple[str, dict]:
    table = untimed(json.loads(path.read_text()))
    return sha(json.dumps(table, sort_keys=True)), table["methods"]


def predictions_digest(path: Path) -> str:
    import pandas as pd

    df = pd.read_csv(path)
    df = df[[c for c in df.columns if not c.endswith("_seconds")]]
    return sha(df.to_csv(index=False))


def weights_digest(path: Path) -> str:
    import torch

    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    state = ckpt.get("state_dict") or ckpt.get("model") or {}
    h = hashlib.sha256()
    for k in sorted(state):
        h.update(k.encode())
        h.update(state[k].detach().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def recording_digest(path: Path) -> tuple[str, int, int]:
    """Every row of every entity of the recording, read back with Rerun's reader, as
    sorted text (row ids, log time and the recording's start time left out); returns the
    digest, the entities and the rows."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    rows: dict[str, list[str]] = {}
    for store in reader.recordings():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch().to_pylist()
            for row in batch:
                kept = {
                    k: v
                    for k, v in row.items()
                    if v is not None
                    and k not in ("rerun.controls.RowId", "log_time", "RecordingInfo:start_time")
                }
                rows.setdefault(chunk.entity_path, []).append(repr(sorted(kept.items())))
    text = "\n".join(f"{e}\t{r}" for e in sorted(rows) for r in sorted(rows[e]))
    return sha(text), len(rows), sum(len(r) for r in rows.values())


def corpora(work: Path) -> tuple[Path, Path]:
    corpus, mic = work / "corpus", work / "corpus_mic"
    for folder, args in (
        (corpus, ["--sessions", "12", "--seed", "7"]),
        (mic, ["--sessions", "6", "--seed", "8", "--mic", str(MIC)]),
    ):
        if not folder.exists():  # written whole, then renamed: a cut-off run leaves none
            part = folder.with_name(folder.name + ".part")
            shutil.rmtree(part, ignore_errors=True)
            mhri("record", "synth", *args, "--out", str(part))
            part.rename(folder)
    return corpus, mic


def plain_flags() -> list[str]:
    """The train options of a model without the wide path nor early stopping, spelled
    the same before and after --wide/--validation took the recipe's defaults (before,
    there was no --no-wide: no wide path was the default)."""
    helptext = subprocess.run(
        [sys.executable, "-m", "mhri_replay", "train", "--help"], capture_output=True, text=True
    ).stdout
    return ["--no-wide"] * ("--no-wide" in helptext) + ["--validation", "0"]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True, help="write the results and digests here")
    ap.add_argument("--work", default="/tmp/bench_house", help="the corpora (kept)")
    ap.add_argument("--compare", help="an earlier --out: its digests beside these")
    ap.add_argument("--runs", default="recipe,plain,pixels", help="the trainings to run")
    ap.add_argument("--no-replay", action="store_true", help="leave the replays out")
    args = ap.parse_args()
    out, work = Path(args.out), Path(args.work)
    out.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"])
    python_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    from mcap.reader import make_reader

    with open(SAMPLE, "rb") as f:
        n = sum(1 for _ in make_reader(f).iter_messages())
    print(
        f"python -c pass: {python_s:.3f} s; bare MCAP iteration of {SAMPLE.name}: "
        f"{time.perf_counter() - t0:.3f} s ({n} messages)"
    )
    corpus, mic = corpora(work)
    runs = {
        "recipe": (corpus, ["--wide", "--validation", "0.2"]),
        "plain": (corpus, plain_flags()),
        "pixels": (
            mic,
            [
                "--folds",
                "2",
                "--epochs",
                "3",
                "--video-encoder",
                "cnn",
                "--people",
                "crops",
                "--audio-cues",
                "--mouth-cues",
                *plain_flags(),
            ],
        ),
    }
    chosen = args.runs.split(",")
    digests: dict[str, str] = {}
    for name, (logs, flags) in runs.items():
        if name not in chosen:
            continue
        model = out / f"{name}.pt"
        s = mhri(
            "train",
            str(logs),
            *COMMON,
            *flags,
            "--json",
            str(out / f"{name}.json"),
            "--predictions",
            str(out / f"{name}_cv.csv"),
            "--out",
            str(model),
        )
        digests[f"{name}: Table I"], methods = table_digest(out / f"{name}.json")
        digests[f"{name}: CV predictions"] = predictions_digest(out / f"{name}_cv.csv")
        digests[f"{name}: weights"] = weights_digest(model)
        print(f"\n{name}: train {' '.join(flags)} ({s:.0f} s)")
        for method, row in methods.items():
            print(
                f"  {method:42s} "
                + " ".join(
                    f"{k}={v!r}"
                    for k, v in row.items()
                    if k.startswith(("AC", "respond", "speaker", "listener"))
                )
            )
        s = mhri(
            "eval",
            str(logs),
            "--model",
            str(model),
            "--workers",
            "0",
            "--predictions",
            str(out / f"{name}_eval.csv"),
        )
        digests[f"{name}: eval predictions"] = predictions_digest(out / f"{name}_eval.csv")
        print(f"  eval ({s:.0f} s)")
    replays = (
        []
        if args.no_replay
        else [("default", "default")]
        + ([("pixels", str(out / "pixels.pt"))] if "pixels" in chosen else [])
    )
    for name, model in replays:
        rrd = out / f"task_01_{name}.rrd"
        s = mhri(str(SAMPLE), "--model", model, "--save", str(rrd))
        digests[f"replay task_01 ({name} model)"], entities, rows = recording_digest(rrd)
        print(
            f"\nreplay task_01 with the {name} model ({s:.0f} s): {entities} entities, "
            f"{rows} rows read back"
        )
    before = json.loads((Path(args.compare) / "digests.json").read_text()) if args.compare else {}
    (out / "digests.json").write_text(json.dumps(digests, indent=1))
    print(f"\n{'result':40s} {'digest':>18s}" + (f" {'earlier':>18s}" if before else ""))
    same = True
    for k, v in digests.items():
        mark = ""
        if args.compare:
            same &= before.get(k) == v
            mark = f" {before.get(k, '-'):>18s} {'same' if before.get(k) == v else 'DIFFERENT'}"
        print(f"{k:40s} {v:>18s}{mark}")
    if before:
        print("all the same" if same else "some differ")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
