"""The model on the 29 real mpgt hospital conversations (tests/data/real/mpgt/).

    python bench/bench_real_dialogues.py [--model mhri_replay/models/default.pt]
                                         [--cv [--sim DIR]] [--cv-real-only] [--out DIR]

Imports every conversation with the dialogue format (docs/import.md: one
`Speaker: text` line a turn, 2.5 s turns, 0.5 s gaps, placeholder video, the response
from who speaks next), then prints:
- the model (default: the shipped one, trained on the simulator only) on all of them,
  with the transcript's speaker and with it hidden: exact response accuracy ("AC"),
  respond / do-not-respond accuracy and speaker accuracy, beside never-respond (the
  majority class of the simulator, "none") and the text rule ("respond to the
  speaker iff the turn names the robot or ends with '?'");
- with --cv, 6-fold cross-validation grouped by conversation with the shipped model's
  recipe (bench/train_shipped.py): the simulated corpus (--sim DIR, else written) in
  every training fold beside the real training folds, the held-out conversations
  scored, against the same baselines;
- with --cv-real-only, the same folds trained on the conversations alone (text and
  timing; the video is a placeholder, which the model leaves out), with small
  frames and more, smaller steps (below).

The same figures come from the commands it runs: `mhri-replay record import ...`,
`mhri-replay eval DIR [--hide-speaker]` and `mhri-replay train DIR --folds 6 [--also SIM]`.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from mpgt import import_all, run

ROWS = (("model", None), ("never respond", "majority"), ("text rule", "text_rule"))
COLS = ("AC", "respond acc.", "speaker accuracy")


def show(title: str, methods: dict, model_key: str) -> None:
    print(f"\n{title}")
    print(f"{'':34s}" + "".join(f"{c:>18s}" for c in COLS))
    for label, key in ROWS:
        row = methods[key or model_key]
        print(
            f"{label:34s}"
            + "".join(f"{row[c]:17.1f}%" if row.get(c) is not None else f"{'-':>18s}" for c in COLS)
        )
    print(f"n = {methods[model_key]['n']} human turns")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=None, help="default: the shipped model")
    ap.add_argument(
        "--cv", action="store_true", help="also the 6-fold cross-validation with the shipped recipe"
    )
    ap.add_argument("--sim", default=None, help="for --cv: the simulated corpus (else written)")
    ap.add_argument(
        "--cv-real-only",
        action="store_true",
        help="also the 6-fold cross-validation trained on mpgt alone",
    )
    ap.add_argument("--text-encoder", default="hashed:64", help="for --cv-real-only")
    ap.add_argument("--dropout", default="0.3", help="for --cv-real-only")
    ap.add_argument("--jobs", default="3", help="for the CVs: folds in parallel processes")
    ap.add_argument("--out", default=None, help="keep the logs and tables here")
    args = ap.parse_args()
    root = Path(args.out or tempfile.mkdtemp(prefix="mpgt-"))
    root.mkdir(parents=True, exist_ok=True)
    logs = import_all(root)
    model = ["--model", args.model] if args.model else []
    for hidden in (False, True):
        table = root / f"eval{'_hidden' if hidden else ''}.json"
        run(["eval", str(logs), *model, "--json", str(table), *(["--hide-speaker"] * hidden)])
        t = json.loads(table.read_text())
        name = next(iter(t["methods"]))
        show(
            f"model '{name}' on the 29 conversations, speaker "
            f"{'hidden' if hidden else 'from the transcript'}",
            t["methods"],
            name,
        )
    if args.cv:
        from train_shipped import cross_validate, sim_corpus

        table = root / "cv_shipped.json"
        cross_validate(logs, sim_corpus(args.sim, root), table, int(args.jobs))
        t = json.loads(table.read_text())
        for key in ("full", "full:speaker_unknown"):
            show(
                "6-fold cross-validation by conversation, the shipped recipe (the simulated "
                f"corpus in every training fold), speaker "
                f"{'hidden' if key.endswith('unknown') else 'from the transcript'}",
                t["methods"],
                key,
            )
    if args.cv_real_only:
        table = root / "cv.json"
        # The video is a placeholder: the smallest frames keep the run short, and the
        # model leaves them out anyway. 24 conversations a fold are few: at the defaults
        # (10 epochs of batches of 8) the model makes 30 steps and stays at never-respond,
        # so more, smaller steps; a narrow text path with more dropout over-fits less;
        # the wide path from the cues and the turn context, and early stopping on a fifth
        # of the training conversations (66.9 % without them, 68.5 % with them).
        run(
            [
                "train",
                str(logs),
                "--folds",
                "6",
                "--jobs",
                args.jobs,
                "--variants",
                "full",
                "--size",
                "32x24",
                "--frames",
                "1",
                "--head-crop",
                "0",
                "--threads",
                "1",
                "--epochs",
                "30",
                "--batch-size",
                "4",
                "--lr",
                "2e-3",
                "--dropout",
                args.dropout,
                "--text-encoder",
                args.text_encoder,
                "--wide",
                "--validation",
                "0.2",
                "--json",
                str(table),
                "--no-progress",
            ]
        )
        t = json.loads(table.read_text())
        for key in ("full", "full:speaker_unknown"):
            show(
                f"6-fold cross-validation by conversation ({args.text_encoder}), "
                f"speaker {'hidden' if key.endswith('unknown') else 'from the transcript'}",
                t["methods"],
                key,
            )
    print(f"\nlogs and tables in {root}")


if __name__ == "__main__":
    main()
