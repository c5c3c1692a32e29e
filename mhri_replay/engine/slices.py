"""Slices: Table I broken down by a session's scenario, group size, transcript source
(manual or asr), whether its cameras were seen, the gaze category, or any key of the
session metadata (``--by KEY``, repeatable: the groups of every key together), with
the count of scored utterances in each."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from mhri_replay.core.errors import printable
from mhri_replay.core.vocabulary import GAZE_CATEGORY_NAMES
from mhri_replay.engine.evaluate import TableOne
from mhri_replay.engine.results import scored_rows

if TYPE_CHECKING:
    import pandas as pd

COLUMNS = ("AC (G != L)", "AC (G = L)", "AC (no gaze)", "AC")


def tally_frame(df: pd.DataFrame, by: Sequence[str]) -> dict[tuple[str, ...], TableOne]:
    """(method, *values of ``by``) -> Table I of a result table's scored rows."""
    df = scored_rows(df)
    if df.empty:
        return {}
    keys = list(by)
    df = df.copy()
    df[keys] = df[keys].astype(object).where(df[keys].notna(), "(none)")
    out: dict[tuple[str, ...], TableOne] = {}
    for method in df["method"].unique():  # the methods in their order, each one's slices sorted
        for name, g in df[df["method"] == method].groupby(keys, sort=True):
            values = name if isinstance(name, tuple) else (name,)
            out[(str(method), *(str(v) for v in values))] = TableOne().add(g)
    return out


def slice_table(tally: dict[Any, TableOne], by: Sequence[str]) -> list[dict[str, Any]]:
    """One record a (method, slice): the slice values, n and the accuracies; the methods
    in the order they first come, each one's slices sorted."""
    order: dict[str, int] = {}
    for key in tally:
        order.setdefault(key[0], len(order))
    out = []
    for key, t in sorted(tally.items(), key=lambda kv: (order[kv[0][0]], kv[0][1:])):
        method, *values = key
        if not t.n:
            continue  # a group of rows none of which is scored (the robot's turns)
        row = t.row()
        wrong = t.n - (t.ok_mis + t.ok_ali + t.ok_none)
        # The gaze categories by the names every other table gives them (Table I's)
        shown = [
            GAZE_CATEGORY_NAMES.get(v, v) if k == "gaze_category" else v
            for k, v in zip(by, values, strict=True)
        ]
        out.append(
            {
                "method": method,
                **dict(zip(by, shown, strict=True)),
                "n": row["n"],
                "wrong": wrong,
                **{c: row[c] for c in COLUMNS},
            }
        )
    return out


def slices(df: pd.DataFrame, by: Sequence[str]) -> list[dict[str, Any]]:
    """``slice_table`` of a result table held in memory."""
    return slice_table(tally_frame(df, by), by)


def format_slices(
    records: list[dict[str, Any]], by: Sequence[str], names: dict[str, str] | None = None
) -> str:
    """The slices as a plain-text table, method by method."""
    if not records:
        return "no scored utterances to slice"
    # Slice values and keys come from the logs' metadata: printable before they are sized.
    shown = [
        {
            **r,
            **{k: printable(r[k], 80) for k in by},
            "method": printable((names or {}).get(r["method"], r["method"]), 80),
        }
        for r in records
    ]
    keys = {k: printable(k, 80) for k in by}
    width = {k: max(len(keys[k]), *(len(r[k]) for r in shown)) for k in by}
    mw = max(len("method"), *(len(r["method"]) for r in shown))
    head = f"{'method':<{mw}} " + " ".join(f"{keys[k]:<{width[k]}}" for k in by)
    lines = [
        f"\nslices by {', '.join(keys.values())}",
        head + f" {'n':>6} {'wrong':>6}" + "".join(f"{c:>13}" for c in COLUMNS),
    ]
    for r in shown:
        cells = "".join(f"{r[c]:12.1f}%" if r[c] is not None else f"{'-':>13}" for c in COLUMNS)
        lines.append(
            f"{r['method']:<{mw}} "
            + " ".join(f"{r[k]:<{width[k]}}" for k in by)
            + f" {r['n']:>6} {r['wrong']:>6}{cells}"
        )
    return "\n".join(lines)


__all__ = ["format_slices", "slice_table", "slices", "tally_frame"]
