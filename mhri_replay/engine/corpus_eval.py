"""Evaluation over a corpus: one session a task through ``runner``, Table I from the table.

``EvalTask`` scores one log on a worker (``evaluate.session_rows``: the model's
streaming decisions, the gaze if-then rule and the majority class, one row per scored
utterance and method); ``tally_parquet`` sums the runner's table batch by batch into
Table I (``evaluate.TableOne``), so the rows of a corpus are never held at once.
"""

from __future__ import annotations

import hashlib
import tempfile
from collections.abc import Hashable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from mhri_replay.core.errors import InputError
from mhri_replay.engine.evaluate import AVERAGING, TableOne
from mhri_replay.engine.results import result_schema
from mhri_replay.engine.runner import RunConfig, RunReport, run_corpus
from mhri_replay.logs.corpus import resolve_corpus

# The one result table (``results``) without its ``log`` column, which the runner adds.
SCHEMA = result_schema(with_log=False)
# What Table I reads of the table.
TALLY_COLUMNS = ("method", "scored", "gaze_category", "correct", "speaker_pred", "speaker_correct",
                 "listeners_true", "listeners_pred", "listeners_annotated", "response_true",
                 "response_pred", "no_decision", "model_seconds", "total_seconds")
BATCH_ROWS = 8_192  # rows read back at a time: a few MB


@dataclass(frozen=True)
class EvalTask:
    """Score one log with a checkpoint and the two baselines. The checkpoint travels as
    its bytes, so the workers of a cluster need no copy of the file."""

    name: str  # the model's name, its file's stem
    checkpoint: bytes = field(repr=False)
    digest: str = ""  # sha256 of ``checkpoint``: what the workers' prepared model is keyed by
    hide_speaker: bool = False  # leave the transcript's speaker out of the model's inputs
    suffix: str = ".pt"  # of the model file: a torch checkpoint, or a weights-only file
    by: tuple[str, ...] = ()  # session-metadata keys asked for as slices: a column each
    schema: pa.Schema = field(default=SCHEMA, compare=False, repr=False)
    source: str = field(default="", compare=False)  # the model file's path, as given

    @classmethod
    def of(cls, path: str | Path, hide_speaker: bool = False, by: tuple[str, ...] = ()
           ) -> EvalTask:
        from mhri_replay.core.errors import ModelError
        from mhri_replay.core.files import read_input
        from mhri_replay.core.limits import MAX_CHECKPOINT_BYTES

        # Through core.files: a model file swapped for a FIFO since it was loaded is one
        # line, not a read that waits for ever (the workers check these bytes again).
        data = read_input(path, "model file", MAX_CHECKPOINT_BYTES, ModelError)
        return cls(Path(path).stem, data, hashlib.sha256(data).hexdigest(), hide_speaker,
                   Path(path).suffix, tuple(by), result_schema(by, with_log=False), str(path))

    def key(self) -> Hashable:
        return ("eval", self.digest, self.hide_speaker)

    def prepare(self) -> Any:
        from mhri_replay.model.checkpoint import load_checkpoint

        with tempfile.TemporaryDirectory(prefix="mhri-replay-") as tmp:
            path = Path(tmp) / f"{self.name}{self.suffix}"  # the stem is the model's name
            path.write_bytes(self.checkpoint)
            return load_checkpoint(path)  # predict_log streams on one thread

    def rows(self, loaded, path: Path) -> pa.Table:
        from mhri_replay.engine.evaluate import session_rows
        from mhri_replay.logs.reader import SessionLog

        df = session_rows(loaded, SessionLog(path), self.hide_speaker, self.by)
        return pa.Table.from_pandas(df.reindex(columns=self.schema.names), schema=self.schema,
                                    preserve_index=False)


def corpus_task(method, by: tuple[str, ...] = ()) -> EvalTask | None:
    """The task that scores a log with ``method`` (an ``engine.methods.Method``) on the
    corpus runner's workers, for a method that can travel there; None: it runs in this
    process."""
    travels = method.corpus_model()
    return None if travels is None else EvalTask.of(travels[0], travels[1], by)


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


def score_corpus(loaded, corpus: list[str], out: str | Path, run: RunConfig,
                 hide_speaker: bool = False, by: tuple[str, ...] = (),
                 ) -> tuple[RunReport, dict[str, Any]]:
    """Score every log of ``corpus`` (folders, globs, list files, URIs) with the loaded
    model ``loaded`` (or the ``EvalTask`` of a method: ``corpus_task``) into the
    Parquet table ``out``, as ``run`` says; returns the run's
    report and Table I (as ``evaluate.tables`` gives it). A corpus of one log is scored
    in this process, and what is wrong with it is the command's error."""
    entries = resolve_corpus(corpus)
    single = len(entries) == 1
    if single:
        run = RunConfig(workers=0, progress=run.progress)
    task = loaded if isinstance(loaded, EvalTask) else EvalTask.of(loaded.path, hide_speaker, by)
    by = task.by
    report = run_corpus(entries, task, out, run,
                        on_skip=(lambda entry, why: None) if single else None)
    if not report.done:
        why = report.skipped[0][1]
        raise InputError(why if single else f"no log could be scored ({len(entries)} "
                         f"skipped); the first: {why}")
    methods = {m: t.row() for m, t in tally_parquet(out).items()}
    if not methods or not any(t["n"] for t in methods.values()):
        from mhri_replay.engine.evaluate import nothing_to_score

        raise nothing_to_score([e for e in corpus])
    table = {"averaging": AVERAGING, "methods": methods, "model": task.source,
             "logs": report.done, "skipped": [list(s) for s in report.skipped]}
    if by:
        from mhri_replay.engine.slices import slice_table

        table["slices"] = slice_table(tally_parquet(out, tuple(by)), by)
    return report, table


__all__ = ["SCHEMA", "EvalTask", "score_corpus", "tally_parquet"]
