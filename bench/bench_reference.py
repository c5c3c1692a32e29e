"""Does a network use what its inputs carry? Simple learners on its own inputs beside it.

    python bench/bench_reference.py --train SIM MPGT --test T1 [T2 ...] [--model SPEC ...]
                                    [--mpgt MPGT] [--json out.json]

Logistic regression and gradient-boosted trees (scikit-learn) are trained on fixed
per-utterance vectors pooled from the network's own inputs (bench/pooled.py, through
``inputs.dataset``) of the ``--train`` logs (the shipped recipe's corpus: its simulated
sessions and the imported mpgt conversations), their settings chosen on session-grouped
splits of those logs only. On the unseen ``--test`` corpora (each its own simulator
seed) they are printed beside each ``--model`` (any spec of `eval --model`; none: the
shipped model) and the gaze and text rules, on the same rows, in one run: AC on G != L,
G = L and all, respond accuracy and the share of turns answered, per test corpus and
pooled, then a paired bootstrap over the test sessions of the differences, and the
targets of issue 36 (the model >= the trees - 1 on all; >= the gaze rule + 10 on all and
+ 30 on G != L). ``--mpgt``: the learners' 6-fold CV by conversation on those logs
(``crossval.folds_of(n, 6, 0)``, the folds of bench/gap.py mpgt), the rest of
``--train`` in every training fold, beside the text rule.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
from gap import FRAMES, figures  # noqa: E402
from pooled import Learner, Rows, pool  # noqa: E402

from mhri_replay.core.vocabulary import NONE_CLASS  # noqa: E402

KEYS = ("G!=L", "G=L", "AC", "respond", "answered")
LEARNERS = {
    "lr": "logistic regression, the network's inputs",
    "hgb": "boosted trees, the network's inputs",
}


def sessions_of(paths: list[str]) -> list:
    from mhri_replay.engine.train import load_corpus

    return load_corpus(paths, FRAMES, progress=False)


def eval_rows(specs: list[str | None], logs: list[str]) -> tuple[pd.DataFrame, list[str]]:
    """The scored rows of each model and of the rules on ``logs`` (eval's own rows)."""
    from mhri_replay.engine.evaluate import method_rows, session_rows
    from mhri_replay.engine.methods import resolve_methods
    from mhri_replay.engine.results import scored_rows
    from mhri_replay.logs.reader import SessionLog

    methods = resolve_methods(specs)
    names = [
        m.name if [x.name for x in methods].count(m.name) == 1 else f"{k}:{m.name}"
        for k, m in enumerate(methods)
    ]
    frames = []
    for path in logs:
        log = SessionLog(path)
        for k, m in enumerate(methods):
            df = scored_rows(session_rows(m, log) if k == 0 else method_rows(m, log))
            df = df.assign(method=df["method"].replace({m.name: names[k]}))
            frames.append(df)
    return pd.concat(frames, ignore_index=True), names


def method_table(df: pd.DataFrame, method: str) -> pd.DataFrame:
    return df[df["method"] == method].set_index(["session", "utterance_id"])


def bootstrap(
    a: pd.Series, b: pd.Series, sessions: pd.Index, draws: int = 2000
) -> tuple[float, float, float]:
    """Paired bootstrap over sessions of AC(a) - AC(b) (right: bool rows, same index)."""
    d = (a.astype(float) - b.astype(float)).groupby(sessions).agg(["sum", "count"])
    per = d.to_numpy()
    rng = np.random.default_rng(0)
    pick = rng.integers(0, len(per), (draws, len(per)))
    s = per[pick].sum(1)
    boots = s[:, 0] / s[:, 1]
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return 100 * float(d["sum"].sum() / d["count"].sum()), 100 * lo, 100 * hi


def line(label: str, v: dict) -> str:
    return f"{label:44s}" + "".join(f"{v[k]:9.1f}" for k in KEYS) + f"{v['n']:7d}"


def header() -> str:
    return f"{'':44s}" + "".join(f"{k:>9s}" for k in KEYS) + f"{'n':>7s}"


def score_tests(
    learners: dict[str, Learner], tests: list[str], specs: list[str | None], text
) -> dict:
    """The learners, the models and the rules on each test corpus and pooled."""
    blocks, names = [], None
    for t in tests:
        df, names = eval_rows(specs, [str(p) for p in _logs(t)])
        rows = pool(sessions_of([t]), text)
        base = method_table(df, names[0])
        for kind, learner in learners.items():
            pred = pd.Series(
                rows.names(learner.predict(rows)),
                index=pd.MultiIndex.from_arrays(
                    [rows.session, rows.utterance], names=["session", "utterance_id"]
                ),
            )
            extra = base.copy()
            extra["response_pred"] = pred.reindex(base.index).fillna(NONE_CLASS)
            extra["method"] = kind
            df = pd.concat([df, extra.reset_index()], ignore_index=True)
        blocks.append(df.assign(test=Path(t).name))
    all_rows = pd.concat(blocks, ignore_index=True)
    out: dict = {}
    methods = [*names, *learners]
    for t in [*(Path(t).name for t in tests), "pooled"]:
        df = all_rows if t == "pooled" else all_rows[all_rows["test"] == t]
        m0 = df[df["method"] == names[0]]
        table = {m: figures(df[df["method"] == m]) for m in methods}
        table["gaze rule"] = figures(m0, "gaze_rule_pred")
        table["text rule"] = figures(m0, "text_rule_pred")
        table["majority (none)"] = figures(m0.assign(none=NONE_CLASS), "none")
        out[t] = table
        print(f"\n{t}: {len(m0)} scored turns, {m0['session'].nunique()} sessions")
        print(header())
        for m in (*names, "gaze rule", "text rule", "majority (none)", *learners):
            print(line(LEARNERS.get(m, m), table[m]))
    print(
        "\npaired bootstrap over the test sessions (2000 draws), AC(a) - AC(b) "
        "[95 % interval], pooled"
    )
    right = {
        m: (lambda d: d["response_pred"] == d["response_true"])(
            all_rows[all_rows["method"] == m].set_index(["test", "session", "utterance_id"])
        )
        for m in methods
    }
    m0 = all_rows[all_rows["method"] == names[0]].set_index(["test", "session", "utterance_id"])
    right["gaze rule"] = m0["gaze_rule_pred"] == m0["response_true"]
    sessions = pd.Index([f"{a}/{b}" for a, b, _ in m0.index])
    out["bootstrap"] = {}
    pairs = [(k, n) for k in learners for n in names] + [(n, "gaze rule") for n in names]
    for a, b in pairs:
        ra, rb = right[a].reindex(m0.index).fillna(False), right[b].reindex(m0.index)
        d, lo, hi = bootstrap(ra, rb, sessions)
        out["bootstrap"][f"{a} - {b}"] = [d, lo, hi]
        print(f"  {LEARNERS.get(a, a):44s} - {b:24s} {d:+6.1f} [{lo:+5.1f}, {hi:+5.1f}]")
    p = out["pooled"]
    print("\ntargets (pooled):")
    for n in names:
        print(
            f"  {n}: AC {p[n]['AC']:.1f} against the trees - 1 = {p['hgb']['AC'] - 1:.1f}; "
            f"against the gaze rule {p[n]['AC'] - p['gaze rule']['AC']:+.1f} on all "
            f"(target +10) and {p[n]['G!=L'] - p['gaze rule']['G!=L']:+.1f} on G != L "
            f"(target +30)"
        )
    return out


def _logs(path: str) -> list[Path]:
    from mhri_replay.logs.reader import find_logs

    return find_logs([path])


def mpgt_cv(rest: Rows, mpgt: str, learners: dict[str, Learner], text) -> dict:
    """The learners' 6-fold CV by conversation on ``mpgt`` (``rest`` in every training
    fold), beside the text rule on the same turns."""
    from mhri_replay.engine.crossval import folds_of

    sessions = sessions_of([mpgt])
    split = folds_of(len(sessions), 6, 0)
    rows = [pool([s], text) for s in sessions]
    right = {k: [] for k in learners}
    for test in split:
        held = set(test.tolist())
        train = _concat([rest, *(r for i, r in enumerate(rows) if i not in held)])
        for k, learner in learners.items():
            fold = Learner(learner.kind, learner.groups, learner.seed)
            fold._fit_one(train, learner.param)
            for i in held:
                right[k].extend(fold.predict(rows[i]) == rows[i].mask)
    df, names = eval_rows([None], [s.path for s in sessions])
    rule = figures(df[df["method"] == names[0]], "text_rule_pred")
    out = {k: 100 * float(np.mean(v)) for k, v in right.items()}
    out["text rule"] = rule["AC"]
    print(
        f"\nmpgt, 6-fold CV by conversation (the other --train logs in every training fold), "
        f"speaker known, {len(right['lr'])} turns: AC"
    )
    for k in learners:
        print(f"  {LEARNERS[k]:44s} {out[k]:6.1f}")
    print(f"  {'text rule':44s} {out['text rule']:6.1f}")
    return out


def _concat(parts: list[Rows]) -> Rows:
    return Rows(
        {g: np.concatenate([p.groups[g] for p in parts]) for g in parts[0].groups},
        *(
            np.concatenate([getattr(p, f) for p in parts])
            for f in ("y", "mask", "speaker", "n_humans", "session", "utterance")
        ),
        [i for p in parts for i in p.ids],
    )


def reference(
    train: list[str],
    tests: list[str],
    specs: list[str | None],
    mpgt: str | None = None,
    text_spec: str = "hashed:512",
    settings: dict | None = None,
) -> dict:
    """The whole benchmark (module docstring); returns its figures."""
    from mhri_replay.inputs.encoders import text_encoder

    t0 = time.perf_counter()
    text = text_encoder(text_spec)
    mpgt_dirs = {str(Path(mpgt).resolve())} if mpgt else set()
    rest = [p for p in train if str(Path(p).resolve()) not in mpgt_dirs]
    rows_rest = pool(sessions_of(rest), text)
    rows = (
        _concat([rows_rest, pool(sessions_of([mpgt]), text)])
        if mpgt and len(rest) < len(train)
        else rows_rest
    )
    print(
        f"training rows: {len(rows)} human turns of {len(set(rows.session))} sessions "
        f"({' '.join(train)}), {int((rows.y < 0).sum())} of a set the pooling cannot name"
    )
    learners = {k: Learner(k) for k in LEARNERS}
    for k, learner in learners.items():
        if settings:  # chosen by an earlier run on the same training logs
            learner.param = settings[k]
            learner._fit_one(rows, learner.param)
            print(f"  {k}: {learner.param} (--settings)")
        else:
            learner.fit(rows)
    out = {
        "tests": score_tests(learners, tests, specs, text),
        "settings": {k: v.param for k, v in learners.items()},
    }
    if mpgt:
        out["mpgt"] = mpgt_cv(rows_rest, mpgt, learners, text)
    print(f"\n({time.perf_counter() - t0:.0f} s)")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--train", nargs="+", required=True, help="the model's training logs")
    ap.add_argument("--test", nargs="+", required=True, help="unseen corpora, one a seed")
    ap.add_argument("--model", nargs="*", default=[], help="models to score (eval --model)")
    ap.add_argument("--mpgt", help="the imported mpgt logs (one of --train): 6-fold CV")
    ap.add_argument("--text-encoder", default="hashed:512", help="the models' text encoder")
    ap.add_argument(
        "--settings",
        help="the learners' settings from an earlier run's --json "
        "on the same --train logs (skips choosing them)",
    )
    ap.add_argument("--json")
    a = ap.parse_args()
    settings = json.loads(Path(a.settings).read_text())["settings"] if a.settings else None
    out = reference(a.train, a.test, a.model or [None], a.mpgt, a.text_encoder, settings)
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
