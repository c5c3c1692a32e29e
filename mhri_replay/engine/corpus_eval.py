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
from mhri_replay.engine.runner import RunConfig, RunReport, run_corpus
from mhri_replay.logs.corpus import resolve_corpus

SCHEMA = pa.schema(
    [("session", pa.string()), ("utterance_id", pa.string()), ("index", pa.int64()),
     ("start_s", pa.float64()), ("end_s", pa.float64()), ("text", pa.string()),
     ("speaker_true", pa.string()), ("listeners_true", pa.string()),
     ("listeners_annotated", pa.bool_()),
     ("gaze_target", pa.string()), ("gaze_category", pa.string()), ("aligned", pa.bool_()),
     ("response_true", pa.string()), ("gaze_rule_pred", pa.string()),
     ("text_rule_pred", pa.string()),
     ("speaker_pred", pa.string()), ("listeners_pred", pa.string()),
     ("response_pred", pa.string()), ("correct", pa.bool_()), ("speaker_correct", pa.bool_()),
     ("listeners_correct", pa.bool_()), ("failure", pa.string()),
     # the model's probability of its own response decision and of the annotated one
     ("response_p", pa.float64()), ("response_true_p", pa.float64()),
     ("no_decision", pa.bool_()), ("model_seconds", pa.float64()), ("total_seconds", pa.float64()),
     ("method", pa.string())])
# What Table I reads of the table.
TALLY_COLUMNS = ("method", "gaze_category", "correct", "speaker_pred", "speaker_correct",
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
    schema: pa.Schema = field(default=SCHEMA, compare=False, repr=False)

    @classmethod
    def of(cls, path: str | Path, hide_speaker: bool = False) -> EvalTask:
        from mhri_replay.core.errors import ModelError
        from mhri_replay.core.files import read_input
        from mhri_replay.core.limits import MAX_CHECKPOINT_BYTES

        # Through core.files: a model file swapped for a FIFO since it was loaded is one
        # line, not a read that waits for ever (the workers check these bytes again).
        data = read_input(path, "model file", MAX_CHECKPOINT_BYTES, ModelError)
        return cls(Path(path).stem, data, hashlib.sha256(data).hexdigest(), hide_speaker,
                   Path(path).suffix)

    def key(self) -> Hashable:
        return ("eval", self.digest, self.hide_speaker)

    def prepare(self) -> Any:
        from mhri_replay.model.checkpoint import load_checkpoint

        with tempfile.TemporaryDirectory(prefix="mhri-replay-") as tmp:
            path = Path(tmp) / f"{self.name}{self.suffix}"  # the stem is the model's name
            path.write_bytes(self.checkpoint)
            return load_checkpoint(path)  # predict_log streams on one thread

    def rows(self, lm, path: Path) -> pa.Table:
        from mhri_replay.engine.evaluate import session_rows
        from mhri_replay.logs.reader import SessionLog

        df = session_rows(lm, SessionLog(path), self.hide_speaker)
        return pa.Table.from_pandas(df.reindex(columns=SCHEMA.names), schema=SCHEMA,
                                    preserve_index=False)


def tally_parquet(path: str | Path) -> dict[str, TableOne]:
    """Table I of each method of a runner's table, in the order the methods appear."""
    tally: dict[str, TableOne] = {}
    for batch in pq.ParquetFile(path).iter_batches(BATCH_ROWS, columns=list(TALLY_COLUMNS)):
        for name, g in batch.to_pandas().groupby("method", sort=False):
            tally.setdefault(str(name), TableOne()).add(g)
    return tally


def score_corpus(lm, corpus: list[str], out: str | Path, run: RunConfig,
                 hide_speaker: bool = False) -> tuple[RunReport, dict[str, Any]]:
    """Score every log of ``corpus`` (folders, globs, list files, URIs) with the loaded
    model ``lm`` into the Parquet table ``out``, as ``run`` says; returns the run's
    report and Table I (as ``evaluate.tables`` gives it). A corpus of one log is scored
    in this process, and what is wrong with it is the command's error."""
    entries = resolve_corpus(corpus)
    single = len(entries) == 1
    if single:
        run = RunConfig(workers=0, progress=run.progress)
    report = run_corpus(entries, EvalTask.of(lm.path, hide_speaker), out, run,
                        on_skip=(lambda entry, why: None) if single else None)
    if not report.done:
        why = report.skipped[0][1]
        raise InputError(why if single else f"no log could be scored ({len(entries)} "
                         f"skipped); the first: {why}")
    methods = {m: t.row() for m, t in tally_parquet(out).items()}
    if not methods:
        from mhri_replay.engine.evaluate import nothing_to_score

        raise nothing_to_score([e for e in corpus])
    return report, {"averaging": AVERAGING, "methods": methods, "model": str(lm.path),
                    "logs": report.done, "skipped": [list(s) for s in report.skipped]}


__all__ = ["SCHEMA", "EvalTask", "score_corpus", "tally_parquet"]
