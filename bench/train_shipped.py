"""The shipped model's recipe, one command: the simulator and the real conversations together.

    python bench/train_shipped.py --out mhri_replay/models/default.pt [--sim DIR] [--work DIR]
    python bench/train_shipped.py --cv [--sim DIR]        the same recipe, 6-fold CV on mpgt

1. The simulated corpus (``SIM``: 120 sessions of 1-4 humans, half of them with manual
   transcripts), written by `mhri-replay record synth` unless --sim gives it.
2. The 29 real mpgt conversations (tests/data/real/mpgt, MIT), imported as dialogue
   transcripts (``bench_real_dialogues.import_all``: the response is whether ARI speaks
   next, the video a placeholder).
3. `mhri-replay train` on both (``TRAIN``): the wide path from the cues and the turn
   context, started from a logistic regression whose L2 strength an inner CV on the
   training set chooses, and early stopping on a fifth of the training sessions; the
   rest the training defaults.

With --cv, step 3 is `mhri-replay train MPGT --folds 6 --also SIM ...`: 6 folds by
conversation, the whole simulated corpus in every training fold, the held-out real
conversations scored (bench/bench_real_dialogues.py --cv runs this).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from mpgt import import_all, run

SIM = ["record", "synth", "--sessions", "120", "--seed", "1", "--humans", "1-4",
       "--config", "manual_transcripts=0.5"]
# The train command's defaults are the recipe (ModelConfig, TrainConfig): the wide path
# (started from a logistic regression) and early stopping on a fifth of the training
# sessions, of each kind (simulated, real) in proportion, 10 epochs, lr 1e-3, batches of
# 8, hashed:512, dropout 0.1; one thread, as the shipped model was trained.
TRAIN = ["--threads", "1", "--no-progress"]


def sim_corpus(sim: str | None, work: Path) -> Path:
    if sim:
        return Path(sim)
    out = work / "sim"
    run([*SIM, "--jobs", "2", "--out", str(out)])
    return out


def cross_validate(mpgt_logs: Path, sim: Path, json_path: Path, jobs: int = 3) -> None:
    run(["train", str(mpgt_logs), "--folds", "6", "--also", str(sim), "--jobs", str(jobs),
         *TRAIN, "--json", str(json_path)])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", help="write the model here")
    ap.add_argument("--cv", action="store_true", help="6-fold CV on mpgt with this recipe")
    ap.add_argument("--sim", help="an existing simulated corpus (else written: minutes)")
    ap.add_argument("--work", help="keep the imported logs (and the corpus) here")
    ap.add_argument("--jobs", type=int, default=3, help="for --cv: folds in parallel")
    args = ap.parse_args()
    if not (args.out or args.cv):
        raise SystemExit("give --out model.pt, --cv, or both")
    work = Path(args.work or tempfile.mkdtemp(prefix="shipped-"))
    work.mkdir(parents=True, exist_ok=True)
    sim = sim_corpus(args.sim, work)
    mpgt = import_all(work)
    if args.cv:
        cross_validate(mpgt, sim, work / "cv.json", args.jobs)
    if args.out:
        run(["train", str(sim), str(mpgt), *TRAIN, "--out", args.out])


if __name__ == "__main__":
    main()
