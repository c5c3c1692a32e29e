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

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from mhri_replay.core.constants import ROBOT_ID, ROLE_ROBOT
from mhri_replay.core.errors import InputError
from mhri_replay.core.vocabulary import (
    GAZE_CONSISTENCY,
    NO_DECISION,
    NONE_CLASS,
    class_name,
    failure_text,
    response_name,
)
from mhri_replay.engine.baselines import gaze_rule, text_rule
from mhri_replay.inputs.session import robot_names, slot_ids
from mhri_replay.llm.method import LlmMethod
from mhri_replay.logs.reader import SessionLog, find_logs
from mhri_replay.model.checkpoint import LoadedModel
from mhri_replay.model.predict import Prediction, predict_log

AVERAGING = ("AC is the accuracy over all scored utterances (human utterances with an "
             "annotation), not the mean of AC (G != L) and AC (G = L)")


SCORE_COLUMNS = ("session", "utterance_id", "index", "start_s", "end_s", "text", "speaker_true",
                 "listeners_true", "gaze_target", "gaze_category", "aligned", "response_true",
                 "gaze_rule_pred")
PREDICTION_COLUMNS = ("speaker_pred", "listeners_pred", "response_pred", "correct",
                      "speaker_correct", "listeners_correct", "failure", "model_seconds",
                      "total_seconds")


def score_session(log: SessionLog, preds: list[Prediction] | None) -> pd.DataFrame:
    """One row per scored utterance (see the module docstring). ``preds`` None gives the
    label columns only (for the baselines)."""
    utts, anns = log.labels()
    by_id = {p.utterance_id: p for p in preds or []}
    robots = {ROBOT_ID} | {p.id for p in log.info.participants if p.role == ROLE_ROBOT}
    names = robot_names(log.info)
    rows = []
    for i, u in enumerate(utts):
        a = anns.get(u.id)
        if a is None or a.speaker in robots:
            continue
        p = by_id.get(u.id)
        true = response_name(a.respond_to)
        row = {"session": log.info.session_id or log.path.stem, "utterance_id": u.id, "index": i,
               "start_s": log.rel_s(u.start_ns), "end_s": log.rel_s(u.end_ns), "text": u.text,
               "speaker_true": a.speaker, "listeners_true": "+".join(sorted(a.listeners)),
               "listeners_annotated": "listeners" not in (a.extra or {}).get("unannotated", ()),
               "gaze_target": a.gaze_target, "gaze_category": a.gaze_category,
               "aligned": None if a.gaze_category is None else
               a.gaze_category == GAZE_CONSISTENCY, "response_true": true,
               "gaze_rule_pred": response_name(gaze_rule(a)),
               "text_rule_pred": response_name(text_rule(u.text, a.speaker, names))}
        if p is not None:
            pred = NO_DECISION if p.error else response_name(p.respond_to)
            row.update(speaker_pred=p.speaker, listeners_pred="+".join(sorted(p.listeners)),
                       response_pred=pred, correct=pred == true,
                       speaker_correct=p.speaker == a.speaker,
                       listeners_correct=set(p.listeners) == set(a.listeners),
                       failure=failure_text(true, pred, p.error), no_decision=bool(p.error),
                       model_seconds=p.model_seconds, total_seconds=p.total_seconds)
        rows.append(row)
    if not rows:  # no scored utterance (only robot turns annotated, say): the columns still
        return pd.DataFrame(columns=list(SCORE_COLUMNS if preds is None
                                         else SCORE_COLUMNS + PREDICTION_COLUMNS))
    return pd.DataFrame(rows)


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
        default_factory=lambda: {"model_seconds": [], "total_seconds": []})

    @property
    def n(self) -> int:
        return self.n_mis + self.n_ali + self.n_none

    def add(self, df: pd.DataFrame) -> TableOne:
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
            self.respond_ok += int(((df["response_pred"] != NONE_CLASS)
                                    == (df["response_true"] != NONE_CLASS)).sum())
        if "no_decision" in df and df["no_decision"].notna().all():
            self.decision_rows += len(df)
            self.no_decision += int(df["no_decision"].astype(bool).sum())
        if "speaker_pred" in df and df["speaker_pred"].notna().all():
            self.scene_rows += len(df)
            self.speaker_ok += int(df["speaker_correct"].astype(bool).sum())
            known = (df["listeners_annotated"].astype(bool) if "listeners_annotated" in df
                     else pd.Series(True, index=df.index))
            self.listener_rows += int(known.sum())
            for t, p in zip(df["listeners_true"][known], df["listeners_pred"][known],
                            strict=True):
                ts, ps = set(filter(None, t.split("+"))), set(filter(None, p.split("+")))
                self.tp += len(ts & ps)
                self.fp += len(ps - ts)
                self.fn += len(ts - ps)
        for col, parts in self.seconds.items():
            parts.append(df[col].to_numpy(np.float64) if col in df else
                         np.full(len(df), np.nan))
        return self

    def row(self) -> dict[str, Any]:
        """The columns (in %), plus scene recognition and the median time a decision
        where every row carries them."""
        def pct(k: int, n: int) -> float | None:
            return 100.0 * (k / n) if n else None

        out: dict[str, Any] = {"AC (G != L)": pct(self.ok_mis, self.n_mis),
                               "AC (G = L)": pct(self.ok_ali, self.n_ali),
                               "AC (no gaze)": pct(self.ok_none, self.n_none),
                               "AC": pct(self.ok_mis + self.ok_ali + self.ok_none, self.n),
                               "respond acc.": pct(self.respond_ok, self.n),
                               "n (G != L)": self.n_mis, "n (G = L)": self.n_ali,
                               "n (no gaze)": self.n_none, "n": self.n}
        if self.scene_rows == self.n:
            out["speaker accuracy"] = pct(self.speaker_ok, self.n)
            out["listener F1"] = (100.0 * 2 * self.tp / max(2 * self.tp + self.fp + self.fn, 1)
                                  if self.listener_rows else None)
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


def baseline_rows(df: pd.DataFrame, pred_col: str | None, majority: pd.Series | None,
                  ) -> pd.DataFrame:
    """Rows scored by the gaze rule (pred_col) or a majority class (majority)."""
    pred = (df[pred_col] if pred_col else majority).to_numpy()
    # one selection of the columns kept (column by column, pandas copies the frame a time)
    base = df[[c for c in df.columns if not c.endswith("_pred") and c not in MODEL_ONLY]].copy()
    base["response_pred"] = pred
    base["correct"] = base["response_pred"] == base["response_true"]
    base["failure"] = [failure_text(t, p) for t, p in zip(base["response_true"], pred, strict=True)]
    return base


def majority_name(lm: LoadedModel, ids: list[str]) -> str:
    """The majority baseline's decision in a session whose slots are ``ids``: the most
    frequent training class among those the session can have (it may have fewer humans
    than the model)."""
    fits = [k for k, c in enumerate(lm.classes) if all(s < len(ids) for s in c)]
    return class_name(lm.classes[lm.priors.majority_class(fits)], ids)


def with_baselines(model_rows: pd.DataFrame, majority_of: dict[str, str]) -> pd.DataFrame:
    """Add the gaze-rule, text-rule and majority rows for the sessions of the first method."""
    if model_rows.empty:
        return model_rows
    first = model_rows[model_rows["method"] == model_rows["method"].iloc[0]]
    gaze = baseline_rows(first, "gaze_rule_pred", None).assign(method="gaze_rule")
    text = baseline_rows(first, "text_rule_pred", None).assign(method="text_rule")
    maj = baseline_rows(first, None, first["session"].map(majority_of)).assign(method="majority")
    return pd.concat([model_rows, gaze, text, maj], ignore_index=True)


def tables(df: pd.DataFrame) -> dict[str, Any]:
    return {"averaging": AVERAGING,
            "methods": {m: table_one(g) for m, g in df.groupby("method", sort=False)}}


def session_rows(lm: LoadedModel, log: SessionLog, hide_speaker: bool = False) -> pd.DataFrame:
    """One log's scored rows: the model's, then the gaze rule's and the majority class's,
    with the probability the model gave its own decision and the annotated one."""
    lm.check_fits(log.info, log.where)
    if not log.has_annotations:
        raise InputError("the log has no annotations to score against", log.where,
                         "evaluate on annotated logs; replay shows unannotated ones")
    preds = list(predict_log(lm, log, hide_speaker))
    df = score_session(log, preds)
    if df.empty:
        return df
    probs = {p.utterance_id: p.response_probs for p in preds}
    for col, of in (("response_p", "response_pred"), ("response_true_p", "response_true")):
        df[col] = [probs[u].get(r, np.nan) for u, r in zip(df.utterance_id, df[of], strict=True)]
    majority = majority_name(lm, slot_ids(log.info))
    return with_baselines(df.assign(method=lm.name), {df["session"].iloc[0]: majority})


def nothing_to_score(logs: list) -> InputError:
    """The error of logs whose annotations score nothing (only robot turns annotated,
    or no gaze annotated)."""
    return InputError("no human utterance of the logs has an annotation with a gaze "
                      "category: there is nothing to score", " ".join(map(str, logs)),
                      "annotate human utterances (listeners, gaze, respond); replay shows "
                      "unannotated logs")


def method_predictions(method: LoadedModel | LlmMethod, log: SessionLog) -> list[Prediction]:
    """A method's decisions on a log, one per utterance: the model's streaming
    predictions, or the LLM's answers."""
    if isinstance(method, LlmMethod):
        return list(method.predictions(log))
    return list(predict_log(method, log))


def evaluate_logs(lm: LoadedModel, paths: list[str], llm: LlmMethod | None = None,
                  hide_speaker: bool = False) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Table I of ``lm`` on the logs of ``paths`` in this process, with its rows (each
    log's, in turn); with ``llm`` the LLM method beside it, both timed in the same run,
    one log after the other. ``corpus_eval`` runs the model alone on workers."""
    logs = find_logs(paths)
    if not logs:
        raise InputError("no session logs given", " ".join(paths))
    opened = [SessionLog(p) for p in logs]
    for log in opened:  # refuse misfits before any work
        lm.check_fits(log.info, log.where)
        if not log.has_annotations:
            raise InputError("the log has no annotations to score against", log.where,
                             "evaluate on annotated logs; replay shows unannotated ones")
    frames, llm_frames = [], []
    for log in opened:
        frames.append(session_rows(lm, log, hide_speaker))
        if llm is not None:
            llm_frames.append(score_session(log, method_predictions(llm, log))
                              .assign(method=llm.name))
    df = pd.concat(frames + llm_frames, ignore_index=True)
    if df.empty:
        raise nothing_to_score(logs)
    if llm is not None:  # the two methods side by side, then the baselines
        rank = df["method"].map({lm.name: 0, llm.name: 1}).fillna(2).to_numpy()
        df = df.iloc[np.argsort(rank, kind="stable")].reset_index(drop=True)
    extra = {} if llm is None else {"llm": {"model": llm.name, "where": llm.chat.where,
                                            "prompt": llm.template.name,
                                            "prompt_sha256": llm.template.sha256,
                                            "answers": llm.stats.line()}}
    return df, {**tables(df), "model": str(lm.path), "logs": len(logs),
                "speaker": "hidden" if hide_speaker else "from the transcript", **extra}


__all__ = ["TableOne", "evaluate_logs", "method_predictions", "score_session", "session_rows",
           "table_one", "tables", "with_baselines"]
