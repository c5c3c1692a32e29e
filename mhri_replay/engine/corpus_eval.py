"""Evaluation over a corpus: one session a task through ``runner``, Table I from the table.

``EvalTask`` scores one log on a worker (``evaluate.session_rows``: the model's
streaming decisions, the gaze if-then rule and the majority class, one row per scored
utterance and method); ``tally_parquet`` sums the runner's table batch by batch into
Table I (``evaluate.TableOne``), so the rows of a corpus are never held at once.
"""

from __future__ import annotations

import contextlib
from collections.abc import Hashable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from mhri_replay.core.errors import InputError, MhriError
from mhri_replay.engine.evaluate import AVERAGING, TableOne
from mhri_replay.engine.methods import Method, NetworkBytes, Portable
from mhri_replay.engine.results import check_metadata_keys, result_schema
from mhri_replay.engine.runner import RunConfig, RunReport, run_corpus
from mhri_replay.logs.corpus import resolve_corpus
from mhri_replay.logs.reader import SessionLog

# The one result table (``results``) without its ``log`` column, which the runner adds.
SCHEMA = result_schema(with_log=False)
# What Table I reads of the table.
TALLY_COLUMNS = (
    "method",
    "scored",
    "gaze_category",
    "correct",
    "speaker_pred",
    "speaker_correct",
    "listeners_true",
    "listeners_pred",
    "listeners_annotated",
    "response_true",
    "response_pred",
    "no_decision",
    "model_seconds",
    "total_seconds",
)
BATCH_ROWS = 8_192  # rows read back at a time: a few MB
# What a row of the table is, for the run's report line.
ROWS_ARE = (
    "result rows (one an utterance and method: every utterance for the method, the "
    "scored ones for each baseline)"
)


@dataclass(frozen=True)
class EvalTask:
    """Score one log with a method packed for the workers (``methods.Portable``: a
    network travels as its model file's bytes, so the workers of a cluster need no copy
    of the file) and the baselines."""

    method: Portable
    by: tuple[str, ...] = ()  # session-metadata keys asked for as slices: a column each
    schema: pa.Schema = field(default=SCHEMA, compare=False, repr=False)

    @classmethod
    def of(cls, path: str | Path, hide_speaker: bool = False, by: tuple[str, ...] = ()) -> EvalTask:
        """The task of a model file."""
        return cls.of_method(NetworkBytes.of(path, hide_speaker), by)

    @classmethod
    def of_method(cls, method: Portable, by: tuple[str, ...] = ()) -> EvalTask:
        return cls(method, tuple(by), result_schema(by, with_log=False))

    @property
    def name(self) -> str:
        return self.method.name

    @property
    def source(self) -> str:
        return self.method.source

    def key(self) -> Hashable:
        return ("eval", self.method.digest)

    def prepare(self) -> Any:
        return self.method.build()

    def rows(self, method, path: Path) -> pa.Table:
        from mhri_replay.engine.evaluate import session_rows
        from mhri_replay.logs.reader import SessionLog

        df = session_rows(method, SessionLog(path), by=self.by)
        return pa.Table.from_pandas(
            df.reindex(columns=self.schema.names), schema=self.schema, preserve_index=False
        )


def corpus_task(method: Method, by: tuple[str, ...] = ()) -> EvalTask | None:
    """The task that scores a log with ``method`` on the corpus runner's workers, for a
    method that can travel there (``Method.portable``); None: it runs in this process."""
    packed = method.portable()
    return None if packed is None else EvalTask.of_method(packed, by)


def tally_parquet(path: str | Path, by: tuple[str, ...] = ()) -> dict[Any, TableOne]:
    """Table I of each method of a runner's table, in the order the methods appear;
    with ``by``, of each (method, *slice values) instead."""
    tally: dict[Any, TableOne] = {}
    columns = list(dict.fromkeys([*TALLY_COLUMNS, *by]))
    for batch in pq.ParquetFile(path).iter_batches(BATCH_ROWS, columns=columns):
        df = batch.to_pandas()
        if by:
            df[list(by)] = df[list(by)].astype(object).where(df[list(by)].notna(), "(none)")
        keys = ["method", *by]
        for name, g in df.groupby(keys if by else "method", sort=False):
            key = str(name) if not by else tuple(str(v) for v in name)
            tally.setdefault(key, TableOne()).add(g)
    return tally


# A pool's workers each start a Python with torch and load the method (seconds each, the
# issue's 3 sample logs spent 11 of 20 s starting 2): with fewer logs than this many a
# worker, a run whose --workers is not given runs in this process.
SMALL_CORPUS_PER_WORKER = 2


def _local_logs(entries: list[str]) -> Iterator[SessionLog]:
    """The corpus's local logs that open (the runner reports the others)."""
    from mhri_replay.logs.corpus import is_uri

    for entry in entries:
        if not is_uri(entry):
            with contextlib.suppress(MhriError, OSError):
                yield SessionLog(entry)


def score_corpus(
    loaded,
    corpus: list[str],
    out: str | Path,
    run: RunConfig,
    hide_speaker: bool = False,
    by: tuple[str, ...] = (),
) -> tuple[RunReport, dict[str, Any]]:
    """Score every log of ``corpus`` (folders, globs, list files, URIs) with the loaded
    model ``loaded`` (or the ``EvalTask`` of a method: ``corpus_task``) into the
    Parquet table ``out``, as ``run`` says; returns the run's
    report and Table I (as ``evaluate.tables`` gives it). A corpus of one log is scored
    in this process, and what is wrong with it is the command's error; a small one
    (``SMALL_CORPUS_PER_WORKER``) too, unless ``run`` names its workers or Ray."""
    entries = resolve_corpus(corpus)
    single = len(entries) == 1
    small = (
        run.workers is None
        and run.ray is None
        and len(entries) < SMALL_CORPUS_PER_WORKER * run.n_workers
    )
    if single or small:
        run = RunConfig(workers=0, progress=run.progress)
    task = loaded if isinstance(loaded, EvalTask) else EvalTask.of(loaded.path, hide_speaker, by)
    by = task.by
    check_metadata_keys(_local_logs(entries), by)  # before the run: a mistyped --by key
    report = run_corpus(
        entries, task, out, run, on_skip=(lambda entry, why: None) if single else None
    )
    if not report.done:
        why = report.skipped[0][1]
        raise InputError(
            why if single else f"no log could be scored ({len(entries)} skipped); the first: {why}"
        )
    methods = {m: t.row() for m, t in tally_parquet(out).items()}
    if not methods or not any(t["n"] for t in methods.values()):
        from mhri_replay.engine.evaluate import nothing_to_score

        raise nothing_to_score([e for e in corpus])
    table = {
        "averaging": AVERAGING,
        "methods": methods,
        "model": task.source,
        "logs": report.done,
        "skipped": [list(s) for s in report.skipped],
        "speaker": "hidden" if hide_speaker else "from the transcript",
    }
    if by:
        from mhri_replay.engine.slices import slice_table

        table["slices"] = slice_table(tally_parquet(out, tuple(by)), by)
    return report, table


def score_methods(
    methods: list[Method],
    corpus: list[str],
    out: str | Path,
    run: RunConfig,
    hide_speaker: bool = False,
    by: tuple[str, ...] = (),
) -> tuple[RunReport | None, dict[str, Any]]:
    """Table I of ``methods`` on ``corpus``, their rows in the Parquet table ``out``
    (the runner's, with the baselines'): one method that travels (``corpus_task``) on
    the corpus runner, as ``run`` says (its report returned); any other method, or
    several, in this process, one log after the other, so that all are timed in the same
    run and one loaded language model serves every log (no report). The same table,
    slices and rows either way."""
    task = corpus_task(methods[0], by) if len(methods) == 1 else None
    if task is not None:
        return score_corpus(task, corpus, out, run, hide_speaker, by)
    from mhri_replay.core.outputs import atomic_path
    from mhri_replay.engine.evaluate import evaluate_logs

    df, table = evaluate_logs(methods, corpus, hide_speaker=hide_speaker, by=by)
    extra = [c for c in df.columns if c not in result_schema().names]
    schema = result_schema(extra)
    with atomic_path(out, where="--predictions") as tmp:
        pq.write_table(
            pa.Table.from_pandas(
                df.reindex(columns=schema.names), schema=schema, preserve_index=False
            ),
            tmp,
        )
    table["skipped"] = []
    if by:
        from mhri_replay.engine.slices import slice_table

        table["slices"] = slice_table(tally_parquet(out, tuple(by)), by)
    return None, table


__all__ = [
    "ROWS_ARE",
    "SCHEMA",
    "SMALL_CORPUS_PER_WORKER",
    "EvalTask",
    "corpus_task",
    "score_corpus",
    "score_methods",
    "tally_parquet",
]
