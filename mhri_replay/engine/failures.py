"""Failures: every wrong response decision of a method across a corpus, ranked.

A failure is a scored utterance whose response decision is not the annotated one. They
are ranked with the confident mistakes first: by the probability the method gave its
wrong decision, highest first (ties: the lowest probability of the right one; a method
without probabilities ranks in corpus order). Only the failures of the one result
table (``engine.results``) are read into memory.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from mhri_replay.core.errors import printable
from mhri_replay.core.vocabulary import GAZE_CATEGORY_NAMES, failure_kind
from mhri_replay.engine.methods import Method
from mhri_replay.engine.replay_records import ReplayedUtterance, SessionReplay
from mhri_replay.engine.runner import LOG_COLUMN

COLUMNS = (
    "rank",
    LOG_COLUMN,
    "session",
    "utterance_id",
    "index",
    "start_s",
    "end_s",
    "text",
    "kind",
    "gaze_category",
    "response_true",
    "response_pred",
    "response_p",
    "response_true_p",
    "failure",
)
MAX_TOP = 10_000  # recordings of more failures than this are no longer looked at


def rank_failures(rows: str | Path, method: str) -> pa.Table:
    """The wrong response decisions of ``method`` in a runner's table, ranked (see the
    module docstring), with their ``rank`` (1 = worst) and ``kind``. Only the failures
    are read into memory."""
    read = [c for c in COLUMNS if c not in ("rank", "kind")]
    t = pq.read_table(
        rows,
        columns=read,
        filters=(pc.field("method") == method)
        & (pc.field("scored") == True)  # noqa: E712
        & (pc.field("correct") == False),  # noqa: E712
    )
    t = t.sort_by(
        [
            ("response_p", "descending"),
            ("response_true_p", "ascending"),
            (LOG_COLUMN, "ascending"),
            ("index", "ascending"),
        ]
    )
    kinds = [
        failure_kind(tr, pr)
        for tr, pr in zip(
            t.column("response_true").to_pylist(),
            t.column("response_pred").to_pylist(),
            strict=True,
        )
    ]
    t = t.add_column(0, "rank", pa.array(range(1, t.num_rows + 1), pa.int64()))
    t = t.append_column("kind", pa.array(kinds, pa.string()))
    return t.select(list(COLUMNS))


def _conf(p: float | None) -> str:
    return f"{'-':>5}" if p is None or p != p else f"{p:5.2f}"


def format_table(t: pa.Table, top: int) -> str:
    head = t.slice(0, top).to_pylist()
    lines = [
        f"{'rank':>5} {'session':<16} {'utterance':<10} {'kind':<30} {'gaze':<15} "
        f"{'conf':>5} {'annotated -> decided':<22} text"
    ]
    for r in head:
        # Every cell from the log is made printable (core.errors.printable, as info does)
        # before it is cut to its width: an escape or a newline cannot leave its cell.
        cell = {
            k: printable(r[k] or "")
            for k in ("session", "utterance_id", "text", "response_true", "response_pred")
        }
        gaze = printable(GAZE_CATEGORY_NAMES.get(r["gaze_category"], r["gaze_category"] or "-"))
        text = cell["text"] if len(cell["text"]) <= 40 else cell["text"][:39] + "…"
        lines.append(
            f"{r['rank']:>5} {cell['session'][:16]:<16} {cell['utterance_id'][:10]:<10} "
            f"{r['kind']:<30} {gaze[:15]:<15} {_conf(r['response_p'])} "
            f"{cell['response_true'] + ' -> ' + cell['response_pred']:<22} {text}"
        )
    return "\n".join(lines)


@dataclass(frozen=True)
class RankedFailure:
    """One of the worst failures, as ``rank_failures`` ranked it, with its session's replay
    by the method (``viz.replayer.write_worst`` draws these, one step a failure)."""

    rank: int  # 1 = worst
    log: str  # the corpus entry (a path or a URI), as the table names it
    replay: SessionReplay  # the whole session, every failure but those ranked unmarked
    index: int  # the failure's place in ``replay.utterances``

    @property
    def utterance(self) -> ReplayedUtterance:
        return self.replay.utterances[self.index]


@contextmanager
def replay_worst(method: Method, worst: pa.Table) -> Iterator[list[RankedFailure]]:
    """The failures of ``worst`` (a slice of ``rank_failures``), in its order, each with its
    session replayed by ``method`` once a session (a remote log fetched for as long as the
    block runs: the recording reads its frames)."""
    from mhri_replay.engine.replay import replay_session
    from mhri_replay.logs.corpus import local_log
    from mhri_replay.logs.reader import SessionLog

    rows = worst.select(["rank", LOG_COLUMN, "utterance_id"]).to_pylist()
    chosen: dict[str, set[str]] = {}
    for r in rows:
        chosen.setdefault(r[LOG_COLUMN], set()).add(r["utterance_id"])
    with ExitStack() as stack:
        replays: dict[str, SessionReplay] = {}
        for entry, uids in chosen.items():
            log = SessionLog(stack.enter_context(local_log(entry)))
            r, _ = replay_session(method, log, speech=False)
            r.utterances = [
                u if u.utterance.id in uids else replace(u, failure="") for u in r.utterances
            ]
            replays[entry] = r
        out = []
        for r in rows:
            replay = replays[r[LOG_COLUMN]]
            index = next(
                k for k, u in enumerate(replay.utterances) if u.utterance.id == r["utterance_id"]
            )
            out.append(RankedFailure(r["rank"], r[LOG_COLUMN], replay, index))
        yield out


__all__ = ["COLUMNS", "MAX_TOP", "RankedFailure", "format_table", "rank_failures", "replay_worst"]
