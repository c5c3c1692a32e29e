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

With --figures, the figures of issues 27 and 36 beside the rules, on folds and seeds fixed
before any setting was tried (bench/gap.py; every recipe seed in SEEDS, mean and spread,
and the seeds' ensemble):
(1) unseen simulated sessions (TESTS: the seeds 90210 x40, 4711 x30, 31337 x30, written
    unless --tests gives them), AC on G != L and all against the gaze rule, respond
    accuracy against the majority class;
(2) mpgt 6-fold CV by conversation (``crossval.folds_of(29, 6, 0)`` whatever the seed),
    the simulated corpus in every training fold, speaker known and hidden, against the
    text rule;
(3) real video against placeholder video (bench/bench_real_faces.py) for the model of
    each seed;
(4) the mean and spread of each over SEEDS;
(5) the reference (bench/bench_reference.py): logistic regression and boosted trees on
    the network's own inputs, trained on the same logs, beside each seed's model and the
    rules on the same test rows, with a paired bootstrap, and their mpgt 6-fold CV.
--quick makes it small (30 simulated sessions, 10 a test seed): a check that it runs.

With --cv, step 3 is `mhri-replay train MPGT --folds 6 --also SIM ...`: 6 folds by
conversation, the whole simulated corpus in every training fold, the held-out real
conversations scored (bench/bench_real_dialogues.py --cv runs this).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from mpgt import import_all, run

SIM = [
    "record",
    "synth",
    "--sessions",
    "120",
    "--seed",
    "1",
    "--humans",
    "1-4",
    "--config",
    "manual_transcripts=0.5",
]
# The train command's defaults are the recipe (ModelConfig, TrainConfig): the wide path
# (started from a logistic regression) and early stopping on a fifth of the training
# sessions, of each kind (simulated, real) in proportion, 10 epochs, lr 1e-3, batches of
# 8, hashed:512, dropout 0.1; one thread, as the shipped model was trained.
TRAIN = ["--threads", "1", "--no-progress"]
SEEDS = (0, 1, 2)  # training seeds of every headline figure (the shipped model is seed 0's)
TESTS = ((90210, 40), (4711, 30), (31337, 30))  # unseen simulated seeds, sessions each
# (the protocol of docs/model.md, 'The evaluation protocol': fixed before any setting)


def sim_corpus(sim: str | None, work: Path) -> Path:
    if sim:
        return Path(sim)
    out = work / "sim"
    run([*SIM, "--jobs", "2", "--out", str(out)])
    return out


def cross_validate(mpgt_logs: Path, sim: Path, json_path: Path, jobs: int = 3) -> None:
    run(
        [
            "train",
            str(mpgt_logs),
            "--folds",
            "6",
            "--also",
            str(sim),
            "--jobs",
            str(jobs),
            *TRAIN,
            "--json",
            str(json_path),
        ]
    )


def test_corpora(given: list[str] | None, work: Path, quick: bool) -> list[Path]:
    if given:
        return [Path(t) for t in given]
    out = []
    for seed, n in TESTS:
        d = work / f"test{seed}"
        if not d.is_dir():
            run(
                [
                    "record",
                    "synth",
                    "--sessions",
                    str(10 if quick else n),
                    "--seed",
                    str(seed),
                    "--jobs",
                    "2",
                    "--out",
                    str(d),
                ]
            )
        out.append(d)
    return out


def figures(sim: Path, mpgt: Path, tests: list[Path], work: Path, model: str | None) -> None:
    """The five figures (module docstring), printed."""
    import argparse as ap

    import bench_real_faces
    import gap

    recipe = ap.Namespace(
        epochs=10,
        lr=1e-3,
        batch_size=8,
        dropout=0.1,
        validation=0.2,
        shuffle_faces=0.5,
        hide_speaker=0.5,
        blank_video=0.25,
        wide=True,
        text_encoder="hashed:512",
        seeds=list(SEEDS),
        oracle_gaze=False,
        model=[model] if model else [],
        json=None,
    )
    models = []  # the recipe's model of each seed (seed 0's is the shipped one)
    for seed in SEEDS:
        m = Path(model) if model and seed == 0 else work / f"seed{seed}.pt"  # --out: seed 0
        if not m.is_file():
            run(["train", str(sim), str(mpgt), *TRAIN, "--seed", str(seed), "--out", str(m)])
        models.append(str(m))
    print("\n== (1) unseen simulated sessions: the recipe trained on the simulator and mpgt ==")
    gap.sim_command(
        ap.Namespace(**vars(recipe), train=[], members=models, test=[str(t) for t in tests])
    )
    print("\n== (2) mpgt, 6-fold CV by conversation, the simulator in every training fold ==")
    gap.mpgt_command(ap.Namespace(**vars(recipe), logs=[str(mpgt)], also=[str(sim)]))
    print("\n== (3) real video against placeholder video, the model of each seed ==")
    (work / "faces").mkdir(parents=True, exist_ok=True)
    blank, real, _ = bench_real_faces.import_both(work / "faces")
    deltas = {False: [], True: []}
    for m in models:
        for hidden in (False, True):
            p = bench_real_faces.scores(m, blank, hidden)
            r = bench_real_faces.scores(m, real, hidden)
            deltas[hidden].append(
                (
                    r["AC"] - p["AC"],
                    r["answered"] - p["answered"],
                    p["AC"],
                    r["AC"],
                    r["answered"],
                    r["truth answered"],
                )
            )
    for hidden, rows in deltas.items():
        a = np.array(rows)
        print(
            f"speaker {'hidden' if hidden else 'known'}: placeholder AC "
            f"{a[:, 2].mean():.1f} +-{a[:, 2].std():.1f}, real AC {a[:, 3].mean():.1f} "
            f"+-{a[:, 3].std():.1f}; real - placeholder AC {a[:, 0].mean():+.1f} "
            f"+-{a[:, 0].std():.1f} (target >= -1); answered {a[:, 4].mean():.1f} % "
            f"(truth {a[0, 5]:.1f} %), real - placeholder {a[:, 1].mean():+.1f} "
            f"+-{a[:, 1].std():.1f} (target within 5); seeds {list(SEEDS)}"
        )
    print("\n== (5) the reference: simple learners on the network's own inputs, same logs ==")
    import bench_reference

    bench_reference.reference(
        [str(sim), str(mpgt)], [str(t) for t in tests], models, mpgt=str(mpgt)
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", help="write the model here")
    ap.add_argument("--cv", action="store_true", help="6-fold CV on mpgt with this recipe")
    ap.add_argument("--sim", help="an existing simulated corpus (else written: minutes)")
    ap.add_argument("--work", help="keep the imported logs (and the corpus) here")
    ap.add_argument("--jobs", type=int, default=3, help="for --cv: folds in parallel")
    ap.add_argument(
        "--figures",
        action="store_true",
        help="the five figures on fixed folds and seeds (module docstring)",
    )
    ap.add_argument("--tests", nargs="*", help="for --figures: unseen simulated corpora")
    ap.add_argument("--quick", action="store_true", help="a small run, to check it works")
    args = ap.parse_args()
    if not (args.out or args.cv or args.figures):
        raise SystemExit("give --out model.pt, --cv, --figures, or several")
    if args.quick:
        SIM[SIM.index("--sessions") + 1] = "30"
    work = Path(args.work or tempfile.mkdtemp(prefix="shipped-"))
    work.mkdir(parents=True, exist_ok=True)
    sim = sim_corpus(args.sim, work)
    mpgt = import_all(work)
    if args.cv:
        cross_validate(mpgt, sim, work / "cv.json", args.jobs)
    if args.out:
        run(["train", str(sim), str(mpgt), *TRAIN, "--out", args.out])
    if args.figures:
        figures(sim, mpgt, test_corpora(args.tests, work, args.quick), work, args.out)


if __name__ == "__main__":
    main()
