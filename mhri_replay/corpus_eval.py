"""Evaluation over a corpus: one session a task through ``runner``, Table I from the table.

``EvalTask`` scores one log: the model's streaming decisions, the gaze if-then rule
and the majority class, one row per scored utterance and method (the columns of
``evaluate.score_session``, plus the probability the model gave its own decision and
the annotated one). ``Tally`` sums a table's rows batch by batch into Table I, so the
table of a corpus is never held whole: what grows with the corpus is one float a row
for the median decision times.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .corpus import resolve_corpus
from .errors import InputError
from .runner import RunReport, run_corpus

SCHEMA = pa.schema(
    [("session", pa.string()), ("utterance_id", pa.string()), ("index", pa.int64()),
     ("start_s", pa.float64()), ("end_s", pa.float64()), ("text", pa.string()),
     ("speaker_true", pa.string()), ("listeners_true", pa.string()),
     ("gaze_target", pa.string()), ("gaze_category", pa.string()), ("aligned", pa.bool_()),
     ("response_true", pa.string()), ("gaze_rule_pred", pa.string()),
     ("speaker_pred", pa.string()), ("listeners_pred", pa.string()),
     ("response_pred", pa.string()), ("correct", pa.bool_()), ("speaker_correct", pa.bool_()),
     ("listeners_correct", pa.bool_()), ("failure", pa.string()),
     # the model's probability of its own response decision and of the annotated one
     ("response_p", pa.float64()), ("response_true_p", pa.float64()),
     ("model_seconds", pa.float64()), ("total_seconds", pa.float64()),
     ("method", pa.string())])


@dataclass(frozen=True)
class EvalTask:
    """Score one log with the checkpoint at ``model_path`` and the two baselines."""

    model_path: str
    schema: pa.Schema = field(default=SCHEMA, compare=False, repr=False)

    def key(self) -> Hashable:
        st = Path(self.model_path).stat()
        return ("eval", self.model_path, st.st_size, st.st_mtime_ns)

    def prepare(self) -> Any:
        import torch

        from .checkpoint import load_checkpoint

        # One decision is a few small ops: more threads only add synchronisation, and the
        # workers already use every core.
        torch.set_num_threads(1)
        return load_checkpoint(self.model_path)

    def rows(self, lm, path: Path) -> pa.Table:
        return pa.Table.from_pandas(session_rows(lm, path).reindex(columns=SCHEMA.names),
                                    schema=SCHEMA, preserve_index=False)


def session_rows(lm, path: Path) -> pd.DataFrame:
    """The model's rows of one log, then the gaze rule's and the majority class's."""
    from .dataset import class_name, slot_ids
    from .evaluate import score_session, with_baselines
    from .log_reader import SessionLog
    from .predict import predict_log

    log = SessionLog(path)
    lm.check_fits(log.info, log.where)
    if not log.has_annotations:
        raise InputError("the log has no annotations to score against", log.where,
                         "evaluate on annotated logs; replay shows unannotated ones")
    preds = list(predict_log(lm, log))
    df = score_session(log, preds)
    if df.empty:
        return df
    probs = {p.utterance_id: p.response_probs for p in preds}
    df["response_p"] = [probs[u].get(r, np.nan) for u, r in zip(df.utterance_id,
                                                                 df.response_pred, strict=True)]
    df["response_true_p"] = [probs[u].get(r, np.nan) for u, r in zip(df.utterance_id,
                                                                      df.response_true,
                                                                      strict=True)]
    majority = class_name(lm.classes[lm.priors.majority_class()], slot_ids(log.info))
    return with_baselines(df.assign(method=lm.name), {df["session"].iloc[0]: majority})


@dataclass
class _Counts:
    n_mis: int = 0
    ok_mis: int = 0
    n_ali: int = 0
    ok_ali: int = 0
    scene_rows: int = 0  # rows with the scene recognition (the model's, not a baseline's)
    speaker_ok: int = 0
    tp: int = 0
    fp: int = 0
    fn: int = 0
    model_s: list[np.ndarray] = field(default_factory=list)
    total_s: list[np.ndarray] = field(default_factory=list)

    @property
    def n(self) -> int:
        return self.n_mis + self.n_ali


@dataclass
class Tally:
    """Table I summed over row batches (``add``), in the methods' order of appearance."""

    methods: dict[str, _Counts] = field(default_factory=dict)

    def add(self, df: pd.DataFrame) -> Tally:
        for name, g in df.groupby("method", sort=False):
            c = self.methods.setdefault(str(name), _Counts())
            aligned, correct = g["aligned"].astype(bool), g["correct"].astype(bool)
            c.n_mis += int((~aligned).sum())
            c.ok_mis += int((correct & ~aligned).sum())
            c.n_ali += int(aligned.sum())
            c.ok_ali += int((correct & aligned).sum())
            if "speaker_pred" in g and g["speaker_pred"].notna().all():
                c.scene_rows += len(g)
                c.speaker_ok += int(g["speaker_correct"].astype(bool).sum())
                for t, p in zip(g["listeners_true"], g["listeners_pred"], strict=True):
                    ts, ps = set(filter(None, t.split("+"))), set(filter(None, p.split("+")))
                    c.tp, c.fp, c.fn = c.tp + len(ts & ps), c.fp + len(ps - ts), c.fn + len(ts - ps)
            for col, out in (("model_seconds", c.model_s), ("total_seconds", c.total_s)):
                if col in g:
                    out.append(g[col].to_numpy(np.float64))
        return self

    def table(self) -> dict[str, dict[str, Any]]:
        def pct(k: int, n: int) -> float | None:
            return 100.0 * k / n if n else None

        out = {}
        for name, c in self.methods.items():
            n = c.n
            row: dict[str, Any] = {"AC (G != L)": pct(c.ok_mis, c.n_mis),
                                   "AC (G = L)": pct(c.ok_ali, c.n_ali),
                                   "AC": pct(c.ok_mis + c.ok_ali, n), "n (G != L)": c.n_mis,
                                   "n (G = L)": c.n_ali, "n": n}
            if c.scene_rows == n and n:
                row["speaker accuracy"] = pct(c.speaker_ok, n)
                row["listener F1"] = 100.0 * 2 * c.tp / max(2 * c.tp + c.fp + c.fn, 1)
            for label, parts in (("model ms (median)", c.model_s),
                                 ("total ms (median)", c.total_s)):
                values = np.concatenate(parts) if parts else np.zeros(0)
                if len(values) and not np.isnan(values).any():
                    row[label] = float(1e3 * np.median(values))
            out[name] = row
        return out


TALLY_COLUMNS = ("method", "aligned", "correct", "speaker_pred", "speaker_correct",
                 "listeners_true", "listeners_pred", "model_seconds", "total_seconds")


def tally_parquet(path: str | Path, batch_rows: int = 65_536) -> Tally:
    """Table I of a runner's table, read ``batch_rows`` rows at a time."""
    tally = Tally()
    for batch in pq.ParquetFile(path).iter_batches(batch_rows, columns=list(TALLY_COLUMNS)):
        tally.add(batch.to_pandas())
    return tally


def score_corpus(lm, corpus: list[str], out: str | Path, run) -> RunReport:
    """Score every log of ``corpus`` (folders, globs, list files, URIs) with the loaded
    model ``lm`` into the Parquet table ``out``, as ``run`` (a ``RunConfig``) says."""
    entries = resolve_corpus(corpus)
    report = run_corpus(entries, EvalTask(str(lm.path)), out, run)
    if not report.done:
        entry, why = report.skipped[0]
        raise InputError(f"no log could be scored; the first said: {why}", entry,
                         "check the logs and the model")
    return report


__all__ = ["SCHEMA", "EvalTask", "Tally", "score_corpus", "session_rows", "tally_parquet"]
