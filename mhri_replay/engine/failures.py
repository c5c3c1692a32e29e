"""Failures: every wrong response decision of a method across a corpus, ranked.

A failure is a scored utterance whose response decision is not the annotated one. They
are ranked with the confident mistakes first: by the probability the method gave its
wrong decision, highest first (ties: the lowest probability of the right one; a method
without probabilities ranks in corpus order). Only the failures of the one result
table (``engine.results``) are read into memory.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from mhri_replay.core.errors import printable
from mhri_replay.core.vocabulary import GAZE_CATEGORY_NAMES, failure_kind
from mhri_replay.engine.runner import LOG_COLUMN

COLUMNS = ("rank", LOG_COLUMN, "session", "utterance_id", "index", "start_s", "end_s", "text",
           "kind", "gaze_category", "response_true", "response_pred", "response_p",
           "response_true_p", "failure")
MAX_TOP = 10_000  # recordings of more failures than this are no longer looked at


def rank_failures(rows: str | Path, method: str) -> pa.Table:
    """The wrong response decisions of ``method`` in a runner's table, ranked (see the
    module docstring), with their ``rank`` (1 = worst) and ``kind``. Only the failures
    are read into memory."""
    read = [c for c in COLUMNS if c not in ("rank", "kind")]
    t = pq.read_table(rows, columns=read,
                      filters=(pc.field("method") == method) & (pc.field("scored") == True)  # noqa: E712
                      & (pc.field("correct") == False))  # noqa: E712
    t = t.sort_by([("response_p", "descending"), ("response_true_p", "ascending"),
                   (LOG_COLUMN, "ascending"), ("index", "ascending")])
    kinds = [failure_kind(tr, pr) for tr, pr in zip(t.column("response_true").to_pylist(),
                                                    t.column("response_pred").to_pylist(),
                                                    strict=True)]
    t = t.add_column(0, "rank", pa.array(range(1, t.num_rows + 1), pa.int64()))
    t = t.append_column("kind", pa.array(kinds, pa.string()))
    return t.select(list(COLUMNS))


def _conf(p: float | None) -> str:
    return f"{'-':>5}" if p is None or p != p else f"{p:5.2f}"


def format_table(t: pa.Table, top: int) -> str:
    head = t.slice(0, top).to_pylist()
    lines = [f"{'rank':>5} {'session':<16} {'utterance':<10} {'kind':<30} {'gaze':<15} "
             f"{'conf':>5} {'annotated -> decided':<22} text"]
    for r in head:
        # Every cell from the log is made printable (core.errors.printable, as info does)
        # before it is cut to its width: an escape or a newline cannot leave its cell.
        cell = {k: printable(r[k] or "") for k in ("session", "utterance_id", "text",
                                                  "response_true", "response_pred")}
        gaze = printable(GAZE_CATEGORY_NAMES.get(r["gaze_category"], r["gaze_category"] or "-"))
        text = cell["text"] if len(cell["text"]) <= 40 else cell["text"][:39] + "…"
        lines.append(f"{r['rank']:>5} {cell['session'][:16]:<16} {cell['utterance_id'][:10]:<10} "
                     f"{r['kind']:<30} {gaze[:15]:<15} {_conf(r['response_p'])} "
                     f"{cell['response_true'] + ' -> ' + cell['response_pred']:<22} {text}")
    return "\n".join(lines)



def in_process_rows(methods, corpus: list[str], out: Path, by: tuple[str, ...] = (),
                    ) -> dict:
    """Score a method that does not travel to the corpus runner's workers (a rule, a
    table, the LLM, a user's class) in this process, into the Parquet table ``out`` as
    the runner writes it; returns Table I."""
    from mhri_replay.engine.evaluate import evaluate_logs
    from mhri_replay.engine.results import result_schema

    df, table = evaluate_logs(list(methods), corpus, by=by)
    extra = [c for c in df.columns if c not in result_schema().names]
    pq.write_table(pa.Table.from_pandas(df.reindex(columns=result_schema(extra).names),
                                        schema=result_schema(extra), preserve_index=False),
                   out)
    return table


__all__ = ["COLUMNS", "MAX_TOP", "format_table", "in_process_rows", "rank_failures"]
