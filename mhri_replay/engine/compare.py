"""The comparison ``diff`` makes: N methods (2 or more) on the same logs.

For every method (a failed answer, or a missing prediction, counts as wrong): the
paper's accuracies by gaze category; the scored utterances on which their response
decisions differ and which methods are right on each; an exact McNemar test on the
paired right/wrong decisions of every pair of methods (a two-sided binomial test on
the discordant pairs). ``compare_methods`` does the work and keeps each session's
replays, which ``viz.replayer.write_diff`` records side by side.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mhri_replay.core.errors import InputError, printable
from mhri_replay.engine.methods import Method
from mhri_replay.engine.replay_records import SessionReplay
from mhri_replay.engine.results import check_metadata_keys
from mhri_replay.logs.reader import SessionLog, find_logs

if TYPE_CHECKING:
    import pandas as pd


@dataclass(frozen=True)
class McNemar:
    """Exact McNemar test: ``a_only`` pairs where only method a is right, ``b_only`` only b."""

    a_only: int
    b_only: int

    @property
    def p_value(self) -> float:
        from scipy.stats import binomtest

        n = self.a_only + self.b_only
        return 1.0 if n == 0 else float(binomtest(self.a_only, n, 0.5).pvalue)


def display_names(methods: Sequence[Method]) -> list[str]:
    """The methods' names, numbered where two share one."""
    names = [m.name for m in methods]
    return [f"{n}-{k + 1}" if names.count(n) > 1 else n for k, n in enumerate(names)]


def disagreement_text(names: Sequence[str], true: str | None, preds: Sequence[str]) -> str:
    text = ", ".join(f"{n}: {p}" for n, p in zip(names, preds, strict=True))
    if true is None:
        return text
    right = [n for n, p in zip(names, preds, strict=True) if p == true]
    return f"{text}, annotated: {true} — right: {', '.join(right) or 'neither'}"


@dataclass
class Comparison:
    names: list[str]
    rows: pd.DataFrame  # one row a scored utterance: truth, pred:<name>, correct:<name>
    table: pd.DataFrame  # the one result table of every method (``engine.results``)
    tables: dict[str, dict[str, Any]]  # name -> table_one
    pairs: dict[tuple[str, str], McNemar]
    sessions: list[tuple[list[SessionReplay], dict[str, str]]] = field(default_factory=list)
    slices: list[dict[str, Any]] | None = None  # with --by

    @property
    def mcnemar(self) -> McNemar:
        """The first pair's test (the two methods of a two-way diff)."""
        return next(iter(self.pairs.values()))

    @property
    def disagreements(self) -> pd.DataFrame:
        preds = self.rows[[f"pred:{n}" for n in self.names]]
        return self.rows[preds.nunique(axis=1) > 1]

    def to_dict(self) -> dict[str, Any]:
        d = self.disagreements
        right = {n: int(d[f"correct:{n}"].sum()) for n in self.names}
        right["neither"] = int((~d[[f"correct:{n}" for n in self.names]].any(axis=1)).sum())
        out: dict[str, Any] = {
            "models": list(self.names),
            "tables": self.tables,
            "scored": len(self.rows),
            "disagreements": len(d),
            "right": right,
            "mcnemar": {
                "a_only": self.mcnemar.a_only,
                "b_only": self.mcnemar.b_only,
                "p_value": self.mcnemar.p_value,
            },
            "pairs": [
                {"a": a, "b": b, "a_only": m.a_only, "b_only": m.b_only, "p_value": m.p_value}
                for (a, b), m in self.pairs.items()
            ],
            "utterances": [
                {
                    "log": r["log"],
                    "session": r["session"],
                    "utterance_id": r["utterance_id"],
                    "true": r["response_true"],
                    **{n: r[f"pred:{n}"] for n in self.names},
                    "right": [n for n in self.names if r[f"correct:{n}"]] or ["neither"],
                }
                for r in d.to_dict("records")
            ],
        }
        if self.slices is not None:
            out["slices"] = self.slices
        return out


def compare_methods(
    methods: Sequence[Method], logs: Sequence[str | Path], by: Sequence[str] = (), echo=None
) -> Comparison:
    """Every method on every log (each log checked by every method before any work)."""
    import pandas as pd

    from mhri_replay.engine.evaluate import table_one
    from mhri_replay.engine.replay import replay_session
    from mhri_replay.engine.results import scored_rows

    if len(methods) < 2:
        raise InputError(
            f"{len(methods)} method given",
            "--model",
            "give two or more: --model a.pt --model rule:text, or one with --llm",
        )
    names = display_names(methods)
    paths = find_logs(logs)
    if not paths:
        raise InputError("no session logs given", "diff", "give .mcap files or folders")
    opened = [SessionLog(p) for p in paths]
    check_metadata_keys(opened, by)
    for log in opened:
        for m in methods:
            m.check(log)
    sessions, wide, long = [], [], []
    for log in opened:
        replays = []
        for m, name in zip(methods, names, strict=True):
            r, _ = replay_session(m, log, tsne=False, speech=False, by=by)
            r.rows = r.rows.assign(method=name)
            replays.append(r)
            long.append(r.rows)
        diffs = {}
        for k, u in enumerate(replays[0].utterances):
            preds = [r.utterances[k].response for r in replays]
            if len(set(preds)) > 1:
                diffs[u.utterance.id] = disagreement_text(names, u.true_response, preds)
        sessions.append((replays, diffs))
        scored = [scored_rows(r.rows) for r in replays]
        if scored[0].empty:
            if echo is not None:
                echo(
                    f"note: {log.where}: no annotations; its disagreements are recorded "
                    f"but not scored",
                    err=True,
                )
            continue
        base = scored[0][
            ["log", "session", "utterance_id", "gaze_category", "aligned", "response_true"]
        ].copy()
        for name, s in zip(names, scored, strict=True):
            base[f"pred:{name}"] = s["response_pred"].to_numpy()
            base[f"correct:{name}"] = s["correct"].astype(bool).to_numpy()
        wide.append(base)
    if not wide:
        raise InputError(
            "none of the logs has annotations; there is nothing to score",
            " ".join(map(str, logs)),
            "diff methods on annotated logs",
        )
    rows = pd.concat(wide, ignore_index=True)
    table = pd.concat(long, ignore_index=True)
    tables = {n: table_one(rows.assign(correct=rows[f"correct:{n}"])) for n in names}
    pairs = {
        (a, b): McNemar(
            int((rows[f"correct:{a}"] & ~rows[f"correct:{b}"]).sum()),
            int((rows[f"correct:{b}"] & ~rows[f"correct:{a}"]).sum()),
        )
        for a, b in combinations(names, 2)
    }
    result = Comparison(names, rows, table, tables, pairs, sessions)
    if by:
        from mhri_replay.engine.slices import slices

        result.slices = slices(table, by)
    return result


def format_report(result: Comparison) -> str:
    d = result.to_dict()
    cols = ("AC (G != L)", "AC (G = L)", "AC")
    # Names, sessions, utterance ids and decisions come from files: printable first.
    shown = {n: printable(n, 80) for n in result.names}
    width = max(24, *(len(n) + 2 for n in shown.values()))
    lines = [f"{'method':<{width}}" + "".join(f"{c:>13}" for c in cols)]
    for name in result.names:
        t = result.tables[name]
        lines.append(
            f"{shown[name]:<{width}}"
            + "".join(f"{t[c]:12.1f}%" if t[c] is not None else f"{'-':>13}" for c in cols)
        )
    lines.append(f"n = {d['scored']} scored utterances")
    lines.append("")
    counts = ", ".join(f"{shown[n]} right: {d['right'][n]}" for n in result.names)
    lines.append(
        f"disagreements: {d['disagreements']}  ({counts}, neither: {d['right']['neither']})"
    )
    for u in d["utterances"]:
        preds = ", ".join(f"{shown[n]}: {printable(u[n], 80)}" for n in result.names)
        right = ", ".join(shown.get(n, n) for n in u["right"])
        lines.append(
            f"  {printable(Path(u['log']).name, 80)} {printable(u['utterance_id'], 40)}: "
            f"annotated {printable(u['true'], 80)}, {preds} — right: {right}"
        )
    for p in d["pairs"]:
        lines.append(
            f"exact McNemar: {shown.get(p['a'], p['a'])} only right {p['a_only']}, "
            f"{shown.get(p['b'], p['b'])} only right "
            f"{p['b_only']}, p = {p['p_value']:.4g}"
        )
    return "\n".join(lines)


__all__ = [
    "Comparison",
    "McNemar",
    "compare_methods",
    "disagreement_text",
    "display_names",
    "format_report",
]
