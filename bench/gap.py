"""Where the model loses its points, on fixed folds and seeds: analysis, not a product.

    python bench/gap.py sim --train SIM [MPGT] --test T1 [T2 ...] [--seeds 0,1,2] [options]
    python bench/gap.py mpgt --logs MPGT [--also SIM] [--seeds 0,1,2] [options]
    python bench/gap.py curve --logs MPGT [--sizes 6,12,18,24] [--seeds 0,1,2]

Every figure is trained once a training seed (``--seeds``, weights, batch order and the
augmentation draws) on folds and splits fixed before any setting is tried
(``crossval.folds_of(n, 6, 0)`` for mpgt, whatever the training seed), and printed as
the mean and the spread (population standard deviation) over the seeds, with the
ensemble of the seeds' models (their response and speaker probabilities averaged) beside
them, and the rules on the same rows.

- ``sim``: models trained on ``--train`` (a simulated corpus, and the imported mpgt logs
  for the shipped recipe), scored on unseen simulated corpora (``--test``, each its own
  seed): AC on G != L, G = L and all, respond accuracy, speaker accuracy with the
  speaker hidden; the gaze rule and the majority class ("none") beside them.
  ``--oracle-gaze`` puts the annotated gaze target into the face features (the
  ceiling of a perfect gaze reader).
- ``mpgt``: 6-fold CV by conversation of the 29 mpgt conversations (``--also``: a
  simulated corpus in every training fold); exact accuracy with the speaker known and
  hidden, respond accuracy, beside the text rule.
- ``curve``: the same folds, each training fold cut to its first N conversations (a
  fixed permutation), for the model recipe of ``mpgt`` (without ``--also``) and for a
  logistic regression on the five text cues and the turn context.

The recipe options are those of ``mhri-replay train`` (the shipped recipe's by default:
``--wide --validation 0.2``, the training defaults).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from mhri_replay.core.vocabulary import NONE_CLASS
from mhri_replay.engine.crossval import folds_of
from mhri_replay.engine.evaluate import score_session
from mhri_replay.inputs.session import FrameConfig
from mhri_replay.logs.reader import SessionLog

FRAMES = FrameConfig(4, 96, 72, 24, False)  # the shipped recipe: no frame decoded
ORACLE_COLUMNS = (14, 29)  # turned_end of both cameras: carries the oracle gaze instead


def recipe(args: argparse.Namespace, seed: int):
    from mhri_replay.engine.train import TrainConfig
    from mhri_replay.model.losses import LossConfig

    tc = TrainConfig(
        seed=seed,
        threads=1,
        validation=args.validation,
        epochs=args.epochs,
        lr=args.lr,
        batch_size=args.batch_size,
        shuffle_faces=args.shuffle_faces,
        hide_speaker=args.hide_speaker,
        blank_video=args.blank_video,
    )
    from mhri_replay.model.config import ModelConfig

    model = replace(
        ModelConfig(),
        dropout=args.dropout,
        audio_cues=False,
        mouth_cues=False,
        people="faces",
        wide=args.wide,
        wide_text=False,
        video="none",
    )
    return tc, LossConfig(), model


def load(paths: list[str], oracle: bool = False) -> list:
    from mhri_replay.engine.train import load_corpus

    sessions = load_corpus(paths, FRAMES, progress=False)
    return [with_oracle_gaze(s) for s in sessions] if oracle else sessions


def with_oracle_gaze(s):
    """The session with the speaker's annotated gaze target in its face features: +1 on
    the speaker's slot when the speaker looks at the robot, -1 when elsewhere, 0 for the
    others (so it also says who speaks)."""
    faces = s.faces.copy()
    faces[:, :, list(ORACLE_COLUMNS)] = 0.0
    targets = s.extra.get("gaze_target", [])
    for t, target in enumerate(targets):
        slot = int(s.speaker[t])
        if target and 1 <= slot <= faces.shape[1]:
            faces[t, slot - 1, list(ORACLE_COLUMNS)] = 1.0 if target == s.ids[0] else -1.0
    return replace(s, faces=faces)


def train(sessions: list, args: argparse.Namespace, seed: int, name: str = "model"):
    from mhri_replay.engine.train import fit
    from mhri_replay.inputs.encoders import text_encoder

    tc, lc, model = recipe(args, seed)
    return fit(
        sessions,
        FRAMES,
        text_encoder(args.text_encoder),
        None,
        tc,
        lc,
        model,
        name=name,
        progress=False,
    )


def predictions(lm, s, hide: bool) -> list:
    from mhri_replay.model.predict import predict_session

    return predict_session(lm, s, SessionLog(s.path).info, hide_speaker=hide)


def ensemble(members: list[list]) -> list:
    """The seeds' predictions of one session, averaged: response and speaker
    probabilities; the decision the most probable class."""
    out = []
    for ps in zip(*members, strict=True):
        resp = {k: float(np.mean([p.response_probs[k] for p in ps])) for k in ps[0].response_probs}
        spk = {k: float(np.mean([p.speaker_probs[k] for p in ps])) for k in ps[0].speaker_probs}
        best = max(resp, key=resp.get)
        to = () if best == NONE_CLASS else tuple(best.split("+"))
        out.append(
            replace(
                ps[0],
                response_probs=resp,
                speaker_probs=spk,
                speaker=max(spk, key=spk.get),
                respond=bool(to),
                respond_to=to,
            )
        )
    return out


def scored(sessions: list, preds: dict[int, list]) -> pd.DataFrame:
    return pd.concat(
        [score_session(SessionLog(sessions[i].path), p) for i, p in preds.items()],
        ignore_index=True,
    )


def figures(df: pd.DataFrame, col: str = "response_pred") -> dict[str, float]:
    right = df[col] == df["response_true"]
    mis = df["aligned"] == False  # noqa: E712 (None: no gaze annotation)
    ali = df["aligned"] == True  # noqa: E712
    resp = (df[col] != NONE_CLASS) == (df["response_true"] != NONE_CLASS)
    return {
        "G!=L": 100 * right[mis].mean() if mis.any() else float("nan"),
        "G=L": 100 * right[ali].mean() if ali.any() else float("nan"),
        "AC": 100 * right.mean(),
        "respond": 100 * resp.mean(),
        "answered": 100 * (df[col] != NONE_CLASS).mean(),
        "n": len(df),
    }


def speaker_acc(df: pd.DataFrame) -> float:
    return 100 * float(df["speaker_correct"].mean())


def line(label: str, vals: list[dict], keys: tuple[str, ...]) -> str:
    out = f"{label:38s}"
    for k in keys:
        v = np.array([x[k] for x in vals], float)
        out += f"{v.mean():7.1f}" + (f" +-{v.std():4.1f}" if len(v) > 1 else " " * 6)
    return out


def header(keys: tuple[str, ...]) -> str:
    return f"{'':38s}" + "".join(f"{k:>13s}" for k in keys)


def sim_command(args: argparse.Namespace) -> dict:
    if args.members:  # the seeds' models, trained already (one a seed, in order)
        args.seeds = args.seeds[: len(args.members)]
    train_set = [] if args.members else load(args.train, args.oracle_gaze)
    tests = {t: load([t], args.oracle_gaze) for t in args.test}
    out: dict = {"tests": {}}
    keys = ("G!=L", "G=L", "AC", "respond", "spk hidden")
    per_test: dict[str, dict[str, list]] = {t: {"known": [], "hidden": []} for t in tests}
    t0 = time.perf_counter()
    from mhri_replay.model.checkpoint import load_checkpoint

    given = {m: load_checkpoint(m) for m in args.model}  # existing models, scored as rows
    for name, lm in given.items():
        for t, ss in tests.items():
            df = scored(ss, {i: predictions(lm, s, False) for i, s in enumerate(ss)})
            dh = scored(ss, {i: predictions(lm, s, True) for i, s in enumerate(ss)})
            per_test[t][name] = {**figures(df), "spk hidden": speaker_acc(dh)}
    members = [load_checkpoint(m) for m in args.members] if args.members else None
    for k, seed in enumerate(args.seeds):
        lm = members[k] if members else train(train_set, args, seed)
        for t, ss in tests.items():
            for hide in (False, True):
                per_test[t]["hidden" if hide else "known"].append(
                    {i: predictions(lm, s, hide) for i, s in enumerate(ss)}
                )
    print(
        f"trained {len(args.seeds)} seeds on {len(train_set)} sessions "
        f"({time.perf_counter() - t0:.0f} s with scoring)"
    )
    for t, ss in tests.items():
        rows, ens = [], {}
        for known, hidden in zip(per_test[t]["known"], per_test[t]["hidden"], strict=True):
            df, dh = scored(ss, known), scored(ss, hidden)
            rows.append({**figures(df), "spk hidden": speaker_acc(dh)})
        for kind in ("known", "hidden"):
            ens[kind] = {i: ensemble([m[i] for m in per_test[t][kind]]) for i in range(len(ss))}
        de, deh = scored(ss, ens["known"]), scored(ss, ens["hidden"])
        e = {**figures(de), "spk hidden": speaker_acc(deh)}
        gaze = {**figures(de, "gaze_rule_pred"), "spk hidden": float("nan")}
        de["none"] = NONE_CLASS
        major = {**figures(de, "none"), "spk hidden": float("nan")}
        print(f"\n{t}: {rows[0]['n']} scored utterances, seeds {args.seeds}")
        print(header(keys))
        print(line("model (mean +- sd over seeds)", rows, keys))
        print(line(f"ensemble of the {len(rows)} seeds", [e], keys))
        for name in given:
            print(line(Path(name).name, [per_test[t][name]], keys))
        print(line("gaze rule", [gaze], keys))
        print(line("majority (none)", [major], keys))
        margin = [{"G!=L": r["G!=L"] - gaze["G!=L"], "AC": r["AC"] - gaze["AC"]} for r in rows]
        print(line("model - gaze rule", margin, ("G!=L", "AC")), " (targets +30.0 / +6.7)")
        out["tests"][t] = {"seeds": rows, "ensemble": e, "gaze_rule": gaze, "majority": major}
    return out


def mpgt_command(args: argparse.Namespace) -> dict:
    sessions = load(args.logs)
    also = load(args.also) if args.also else []
    split = folds_of(len(sessions), 6, 0)
    keys = ("AC", "respond", "answered")
    known_runs, hidden_runs = [], []
    t0 = time.perf_counter()
    for seed in args.seeds:
        known, hidden = {}, {}
        for test in split:
            held = set(test.tolist())
            lm = train([s for i, s in enumerate(sessions) if i not in held] + also, args, seed)
            for i in held:
                known[i], hidden[i] = (
                    predictions(lm, sessions[i], False),
                    predictions(lm, sessions[i], True),
                )
        known_runs.append(known)
        hidden_runs.append(hidden)
    print(f"6 folds x {len(args.seeds)} seeds ({time.perf_counter() - t0:.0f} s)")
    out: dict = {}
    for kind, runs in (("speaker known", known_runs), ("speaker hidden", hidden_runs)):
        rows = [figures(scored(sessions, r)) for r in runs]
        ens = scored(sessions, {i: ensemble([r[i] for r in runs]) for i in runs[0]})
        e = figures(ens)
        rule = figures(ens, "text_rule_pred")
        print(f"\nmpgt, 6-fold CV by conversation, {kind}, {rows[0]['n']} human turns")
        print(header(keys))
        print(line("model (mean +- sd over seeds)", rows, keys))
        print(line(f"ensemble of the {len(rows)} seeds", [e], keys))
        print(line("text rule", [rule], keys))
        out[kind] = {"seeds": rows, "ensemble": e, "text_rule": rule}
    return out


def cue_rows(sessions: list) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """The five cues and the turn context of each scored human turn, its label, its
    session."""
    x, y, g = [], [], []
    for k, s in enumerate(sessions):
        since, last_q = 99, False
        for t in range(len(s)):
            if s.is_robot[t]:
                since, last_q = 0, s.texts[t].rstrip().endswith("?")
                continue
            since += 1
            if s.labelled[t] and s.response[t] >= 0:
                x.append([*s.cues[t], t > 0 and bool(s.is_robot[t - 1]), last_q, min(since, 5) / 5])
                y.append(s.response[t] != 0)
                g.append(k)
    return np.array(x, float), np.array(y), g


def curve_command(args: argparse.Namespace) -> dict:
    import warnings

    from sklearn.linear_model import LogisticRegressionCV

    warnings.filterwarnings("ignore")
    sessions = load(args.logs)
    split = folds_of(len(sessions), 6, 0)
    x, y, g = cue_rows(sessions)
    g = np.array(g)
    out: dict = {}
    print(f"{'training conversations':24s}{'model AC':>16s}{'logistic regression':>22s}")
    for size in args.sizes:
        model_runs, lr_runs = [], []
        for seed in args.seeds:
            preds, lr_right = {}, []
            for test in split:
                held = set(test.tolist())
                rest = [
                    i
                    for i in np.random.default_rng([seed, 7]).permutation(len(sessions))
                    if i not in held
                ][:size]
                tr = np.isin(g, rest)
                te = np.isin(g, list(held))
                clf = LogisticRegressionCV(
                    Cs=[0.01, 0.03, 0.1, 0.3, 1, 3], cv=3, max_iter=2000
                ).fit(x[tr], y[tr])
                lr_right += list(clf.predict(x[te]) == y[te])
                if not args.no_model:
                    lm = train([sessions[i] for i in rest], args, seed)
                    preds.update({i: predictions(lm, sessions[i], False) for i in held})
            lr_runs.append(100 * float(np.mean(lr_right)))
            if preds:
                model_runs.append(figures(scored(sessions, preds))["AC"])
        m = (
            f"{np.mean(model_runs):7.1f} +-{np.std(model_runs):4.1f}"
            if model_runs
            else f"{'-':>13s}"
        )
        print(f"{size:<24d}{m:>16s}{np.mean(lr_runs):15.1f} +-{np.std(lr_runs):4.1f}")
        out[size] = {"model": model_runs, "logistic": lr_runs}
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="what", required=True)
    for name in ("sim", "mpgt", "curve"):
        p = sub.add_parser(name)
        p.add_argument("--seeds", default="0,1,2", type=lambda v: [int(x) for x in v.split(",")])
        p.add_argument("--epochs", type=int, default=10)
        p.add_argument("--lr", type=float, default=1e-3)
        p.add_argument("--batch-size", type=int, default=8)
        p.add_argument("--dropout", type=float, default=0.1)
        p.add_argument("--validation", type=float, default=0.2)
        p.add_argument("--shuffle-faces", type=float, default=0.5)
        p.add_argument("--hide-speaker", type=float, default=0.5)
        p.add_argument("--blank-video", type=float, default=0.25)
        p.add_argument("--no-wide", dest="wide", action="store_false")
        p.add_argument("--text-encoder", default="hashed:512")
        p.add_argument("--json", default=None)
        if name == "sim":
            p.add_argument("--train", nargs="*", default=[])
            p.add_argument("--test", nargs="+", required=True)
            p.add_argument("--oracle-gaze", action="store_true")
            p.add_argument("--model", nargs="*", default=[], help="existing models to score too")
            p.add_argument(
                "--members",
                nargs="*",
                default=[],
                help="the seeds' models, trained already (instead of training)",
            )
        else:
            p.add_argument("--logs", nargs="+", required=True)
        if name == "mpgt":
            p.add_argument("--also", nargs="*", default=[])
        if name == "curve":
            p.add_argument(
                "--sizes", default="6,12,18,24", type=lambda v: [int(x) for x in v.split(",")]
            )
            p.add_argument("--no-model", action="store_true")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    out = {"sim": sim_command, "mpgt": mpgt_command, "curve": curve_command}[args.what](args)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
