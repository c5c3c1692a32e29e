"""Evaluation: the paper's Table I for a model on logs, and for cross-validation.

A scored utterance is a human utterance with an annotation. AC (G != L) is the
response accuracy on misaligned ones (Look w/o Speak, Speak w/o Look), AC (G = L) on
aligned ones (Consistency), AC on all scored utterances (those without an annotated
gaze, as in a dialogue transcript, count in AC only): an average over utterances,
not the mean of the two columns (the paper's 59.5 for the gaze rule follows only that
way). A decision is right when it names exactly the annotated set (or "none").
"respond acc." counts only whether a decision responds at all. The table also has the
gaze if-then rule, the text rule (``mhri_replay.engine.baselines``) and the majority class of
the training set, speaker accuracy and listener F1 (micro, over
utterance x participant) of the scene recognition, and the median time a decision.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from mhri_replay.core.errors import InputError
from mhri_replay.core.vocabulary import (
    GAZE_CONSISTENCY,
    NONE_CLASS,
    failure_text,
)
from mhri_replay.engine.methods import Method, as_method, majority_name  # noqa: F401
from mhri_replay.engine.results import check_metadata_keys, result_rows, scored_rows
from mhri_replay.inputs.session import slot_ids
from mhri_replay.logs.reader import SessionLog, find_logs
from mhri_replay.model.loaded import LoadedModel
from mhri_replay.model.predict import Prediction

# The key of a Table I row whose times were read (from a table of predictions), not
# measured in this run: the file they come from.
TIMES_FROM = "times from"
AVERAGING = (
    "AC is the accuracy over all scored utterances (human utterances with an "
    "annotation), not the mean of AC (G != L) and AC (G = L)"
)


def score_session(log: SessionLog, preds: list[Prediction] | None) -> pd.DataFrame:
    """The scored rows of the one result table (``results.result_rows``): human
    utterances with an annotation. ``preds`` None gives the label columns only."""
    return scored_rows(result_rows(log, preds))


@dataclass
class TableOne:
    """Table I of one method, summed over batches of its scored rows (``add``), so a
    corpus's rows need not be held at once; what grows is one float a row for the
    medians of the decision times."""

    n_mis: int = 0
    ok_mis: int = 0
    n_ali: int = 0
    ok_ali: int = 0
    n_none: int = 0  # rows without a gaze category
    ok_none: int = 0
    respond_ok: int = 0  # rows whose decision is right about responding at all
    decision_rows: int = 0  # rows that say whether a decision was given (the LLM's)
    no_decision: int = 0
    scene_rows: int = 0  # rows with the scene recognition (a baseline's have none)
    listener_rows: int = 0  # of those, rows with annotated listeners
    speaker_ok: int = 0
    tp: int = 0  # listeners, over utterance x participant
    fp: int = 0
    fn: int = 0
    seconds: dict[str, list[np.ndarray]] = field(
        default_factory=lambda: {"model_seconds": [], "total_seconds": []}
    )

    @property
    def n(self) -> int:
        return self.n_mis + self.n_ali + self.n_none

    def add(self, df: pd.DataFrame) -> TableOne:
        df = scored_rows(df)  # the robot's turns and unannotated utterances are not counted
        # By the gaze category: a row without one (a dialogue transcript, say) counts in
        # AC and in its own column, never as misaligned.
        category, correct = df["gaze_category"], df["correct"].astype(bool)
        ali = (category == GAZE_CONSISTENCY).to_numpy(bool)
        none = category.isna().to_numpy(bool)
        mis = ~ali & ~none
        self.n_mis += int(mis.sum())
        self.ok_mis += int((correct & mis).sum())
        self.n_ali += int(ali.sum())
        self.ok_ali += int((correct & ali).sum())
        self.n_none += int(none.sum())
        self.ok_none += int((correct & none).sum())
        if "response_pred" in df:
            self.respond_ok += int(
                ((df["response_pred"] != NONE_CLASS) == (df["response_true"] != NONE_CLASS)).sum()
            )
        if "no_decision" in df and df["no_decision"].notna().all():
            self.decision_rows += len(df)
            self.no_decision += int(df["no_decision"].astype(bool).sum())
        if "speaker_pred" in df and df["speaker_pred"].notna().all():
            self.scene_rows += len(df)
            self.speaker_ok += int(df["speaker_correct"].astype(bool).sum())
            known = (
                df["listeners_annotated"].astype(bool)
                if "listeners_annotated" in df
                else pd.Series(True, index=df.index)
            )
            self.listener_rows += int(known.sum())
            for t, p in zip(df["listeners_true"][known], df["listeners_pred"][known], strict=True):
                ts, ps = set(filter(None, t.split("+"))), set(filter(None, p.split("+")))
                self.tp += len(ts & ps)
                self.fp += len(ps - ts)
                self.fn += len(ts - ps)
        for col, parts in self.seconds.items():
            parts.append(df[col].to_numpy(np.float64) if col in df else np.full(len(df), np.nan))
        return self

    def row(self) -> dict[str, Any]:
        """The columns (in %), plus scene recognition and the median time a decision
        where every row carries them."""

        def pct(k: int, n: int) -> float | None:
            return 100.0 * (k / n) if n else None

        out: dict[str, Any] = {
            "AC (G != L)": pct(self.ok_mis, self.n_mis),
            "AC (G = L)": pct(self.ok_ali, self.n_ali),
            "AC (no gaze)": pct(self.ok_none, self.n_none),
            "AC": pct(self.ok_mis + self.ok_ali + self.ok_none, self.n),
            "respond acc.": pct(self.respond_ok, self.n),
            "n (G != L)": self.n_mis,
            "n (G = L)": self.n_ali,
            "n (no gaze)": self.n_none,
            "n": self.n,
        }
        if self.scene_rows == self.n:
            out["speaker accuracy"] = pct(self.speaker_ok, self.n)
            out["listener F1"] = (
                100.0 * 2 * self.tp / max(2 * self.tp + self.fp + self.fn, 1)
                if self.listener_rows
                else None
            )
        for col, name in (("model_seconds", "model"), ("total_seconds", "total")):
            values = np.concatenate(self.seconds[col]) if self.seconds[col] else np.zeros(0)
            if len(values) and not np.isnan(values).any():
                out[f"{name} ms (median)"] = float(1e3 * np.median(values))
                out[f"{name} ms (p99)"] = float(1e3 * np.quantile(values, 0.99))
        if self.n and self.decision_rows == self.n:
            out["no decision"] = self.no_decision
        return out


def table_one(df: pd.DataFrame) -> dict[str, Any]:
    """The paper's Table I columns for scored rows of one method (see ``TableOne``)."""
    return TableOne().add(df).row()


# The model's own columns, which a baseline's rows leave out.
MODEL_ONLY = ("model_seconds", "total_seconds", "no_decision")


def baseline_rows(
    df: pd.DataFrame,
    pred_col: str | None,
    majority: pd.Series | None,
) -> pd.DataFrame:
    """Rows scored by the gaze rule (pred_col) or a majority class (majority)."""
    pred = (df[pred_col] if pred_col else majority).to_numpy()
    # one selection of the columns kept (column by column, pandas copies the frame a time)
    base = df[[c for c in df.columns if not c.endswith("_pred") and c not in MODEL_ONLY]].copy()
    base["response_pred"] = pred
    for col in ("response_p", "response_true_p", "response_probs"):
        base[col] = None
    base["correct"] = base["response_pred"] == base["response_true"]
    base["failure"] = [failure_text(t, p) for t, p in zip(base["response_true"], pred, strict=True)]
    return base


def with_baselines(model_rows: pd.DataFrame, majority_of: dict[str, str]) -> pd.DataFrame:
    """Add the gaze-rule, text-rule and majority rows for the sessions of the first method."""
    if model_rows.empty:
        return model_rows
    first = scored_rows(model_rows[model_rows["method"] == model_rows["method"].iloc[0]])
    if first.empty:
        return model_rows
    gaze = baseline_rows(first, "gaze_rule_pred", None).assign(method="gaze_rule")
    text = baseline_rows(first, "text_rule_pred", None).assign(method="text_rule")
    maj = baseline_rows(first, None, first["session"].map(majority_of)).assign(method="majority")
    return pd.concat([model_rows, gaze, text, maj], ignore_index=True)


def tables(df: pd.DataFrame) -> dict[str, Any]:
    return {
        "averaging": AVERAGING,
        "methods": {m: table_one(g) for m, g in df.groupby("method", sort=False)},
    }


def method_rows(
    method: Method, log: SessionLog, by: Sequence[str] = (), speech: Any = None
) -> pd.DataFrame:
    """One log's rows of the one result table for ``method`` (every utterance)."""
    return result_rows(log, list(method.predictions(log, speech)), method.name, by)


def session_rows(
    loaded: LoadedModel | Method,
    log: SessionLog,
    hide_speaker: bool = False,
    by: Sequence[str] = (),
) -> pd.DataFrame:
    """One log's rows: the method's (a loaded network's, ``hide_speaker`` as asked),
    then the gaze rule's, the text rule's and the majority class's on its scored rows."""
    method = as_method(loaded, hide_speaker)
    method.check(log)
    if not log.has_annotations:
        raise InputError(
            "the log has no annotations to score against",
            log.where,
            "evaluate on annotated logs; replay shows unannotated ones",
        )
    df = method_rows(method, log, by)
    if not scored_rows(df).shape[0]:
        return df
    majority = method.majority(slot_ids(log.info))
    return with_baselines(df, {df["session"].iloc[0]: majority})


def nothing_to_score(logs: list) -> InputError:
    """The error of logs whose annotations score nothing (only robot turns annotated,
    or no gaze annotated)."""
    return InputError(
        "no human utterance of the logs has an annotation with a gaze "
        "category: there is nothing to score",
        " ".join(map(str, logs)),
        "annotate human utterances (listeners, gaze, respond); replay shows unannotated logs",
    )


def method_predictions(method: Method, log: SessionLog) -> list[Prediction]:
    """A method's decisions on a log, one per utterance."""
    return list(method.predictions(log))


def evaluate_logs(
    methods: LoadedModel | Method | Sequence[LoadedModel | Method],
    paths: list[str],
    llm: Method | None = None,
    hide_speaker: bool = False,
    by: Sequence[str] = (),
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Table I of ``methods`` on the logs of ``paths`` in this process, with their rows
    (every utterance of each log, method after method, then the baselines on the first
    method's scored rows); ``llm``: one more method after them (the ``--llm`` options).
    All are timed in the same run, one log after the other. ``corpus_eval`` runs a
    network alone on workers."""
    listed = [
        as_method(m, hide_speaker)
        for m in (methods if isinstance(methods, list | tuple) else [methods])
    ]
    if llm is not None:
        listed.append(llm)
    logs = find_logs(paths)
    if not logs:
        raise InputError("no session logs given", " ".join(paths))
    opened = [SessionLog(p) for p in logs]
    check_metadata_keys(opened, by)
    for log in opened:  # refuse misfits before any work
        for m in listed:
            m.check(log)
        if not log.has_annotations:
            raise InputError(
                "the log has no annotations to score against",
                log.where,
                "evaluate on annotated logs; replay shows unannotated ones",
            )
    frames: list[list[pd.DataFrame]] = [[] for _ in listed]
    for log in opened:
        for k, m in enumerate(listed):
            frames[k].append(session_rows(m, log, by=by) if k == 0 else method_rows(m, log, by))
    df = pd.concat([f for per in frames for f in per], ignore_index=True)
    if scored_rows(df).empty:
        raise nothing_to_score(logs)
    # the methods in the order given, then the baselines
    rank = {m.name: k for k, m in enumerate(listed)}
    order = df["method"].map(rank).fillna(len(listed)).to_numpy()
    df = df.iloc[np.argsort(order, kind="stable")].reset_index(drop=True)
    extra: dict[str, Any] = {}
    for m in listed:
        extra.update(m.describe())
    table = tables(df)
    for m in listed:
        if not getattr(m, "timed", True) and m.name in table["methods"]:
            table["methods"][m.name][TIMES_FROM] = " ".join(map(str, m.files)) or m.name
    first = listed[0]
    return df, {
        **table,
        "model": str(first.files[0]) if first.files else first.name,
        "logs": len(logs),
        "speaker": "hidden" if hide_speaker else "from the transcript",
        **extra,
    }


__all__ = [
    "TIMES_FROM",
    "TableOne",
    "as_method",
    "evaluate_logs",
    "method_predictions",
    "method_rows",
    "score_session",
    "session_rows",
    "table_one",
    "tables",
    "with_baselines",
]
