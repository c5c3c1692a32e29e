"""Evaluation: the paper's Table I for a model on logs, and for cross-validation.

A scored utterance is a human utterance with an annotation. AC (G != L) is the
response accuracy on misaligned ones (Look w/o Speak, Speak w/o Look), AC (G = L) on
aligned ones (Consistency), AC on all scored utterances (those without an annotated
gaze, as in a dialogue transcript, count in AC only): an average over utterances,
not the mean of the two columns (the paper's 59.5 for the gaze rule follows only that
way). A decision is right when it names exactly the annotated set (or "none").
The table also has the gaze if-then rule (``mhri_replay.baselines``) and the
majority class of the training set, speaker accuracy and listener F1 (micro, over
utterance x participant) of the scene recognition, and the median time a decision.
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from .baselines import gaze_rule
from .checkpoint import LoadedModel
from .constants import ROBOT_ID, ROLE_ROBOT
from .errors import InputError
from .inputs import slot_ids
from .llm import LlmMethod
from .log_reader import SessionLog, find_logs
from .predict import Prediction, predict_log
from .vocabulary import GAZE_CONSISTENCY, NO_DECISION, class_name, failure_text, response_name

AVERAGING = ("AC is the accuracy over all scored utterances (human utterances with an "
             "annotation), not the mean of AC (G != L) and AC (G = L)")


def score_session(log: SessionLog, preds: list[Prediction] | None) -> pd.DataFrame:
    """One row per scored utterance (see the module docstring). ``preds`` None gives the
    label columns only (for the baselines)."""
    utts, anns = log.labels()
    by_id = {p.utterance_id: p for p in preds or []}
    robots = {ROBOT_ID} | {p.id for p in log.info.participants if p.role == ROLE_ROBOT}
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
               "gaze_target": a.gaze_target, "gaze_category": a.gaze_category,
               "aligned": None if a.gaze_category is None else
               a.gaze_category == GAZE_CONSISTENCY, "response_true": true,
               "gaze_rule_pred": response_name(gaze_rule(a))}
        if p is not None:
            pred = NO_DECISION if p.error else response_name(p.respond_to)
            row.update(speaker_pred=p.speaker, listeners_pred="+".join(sorted(p.listeners)),
                       response_pred=pred, correct=pred == true,
                       speaker_correct=p.speaker == a.speaker,
                       listeners_correct=set(p.listeners) == set(a.listeners),
                       failure=failure_text(true, pred, p.error), no_decision=bool(p.error),
                       model_seconds=p.model_seconds, total_seconds=p.total_seconds)
        rows.append(row)
    return pd.DataFrame(rows)


def listener_f1(true: pd.Series, pred: pd.Series) -> float:
    tp = fp = fn = 0
    for t, p in zip(true, pred, strict=True):
        ts, ps = set(filter(None, t.split("+"))), set(filter(None, p.split("+")))
        tp, fp, fn = tp + len(ts & ps), fp + len(ps - ts), fn + len(ts - ps)
    return 100.0 * 2 * tp / max(2 * tp + fp + fn, 1)


def table_one(df: pd.DataFrame) -> dict[str, Any]:
    """The paper's Table I columns for scored rows with ``correct`` (in %), plus scene
    recognition and the median time a decision where the rows carry them."""
    def pct(x: pd.Series) -> float | None:
        return float(100.0 * x.mean()) if len(x) else None

    # A log without gaze annotations (no category) counts in AC only.
    mis, ali = df[df["aligned"].eq(False)], df[df["aligned"].eq(True)]
    out: dict[str, Any] = {"AC (G != L)": pct(mis["correct"]), "AC (G = L)": pct(ali["correct"]),
                           "AC": pct(df["correct"]), "n (G != L)": len(mis),
                           "n (G = L)": len(ali), "n": len(df)}
    if "speaker_pred" in df and df["speaker_pred"].notna().all():
        out["speaker accuracy"] = pct(df["speaker_correct"].astype(bool))
        out["listener F1"] = listener_f1(df["listeners_true"], df["listeners_pred"])
    for col, name in (("model_seconds", "model"), ("total_seconds", "total")):
        if col in df and len(df) and df[col].notna().all():
            out[f"{name} ms (median)"] = float(1e3 * df[col].median())
            out[f"{name} ms (p99)"] = float(1e3 * df[col].quantile(0.99))
    if "no_decision" in df and df["no_decision"].notna().all():
        out["no decision"] = int(df["no_decision"].astype(bool).sum())
    return out


def baseline_rows(df: pd.DataFrame, pred_col: str | None, majority: pd.Series | None,
                  ) -> pd.DataFrame:
    """Rows scored by the gaze rule (pred_col) or a majority class (majority)."""
    base = df[[c for c in df.columns if not c.endswith("_pred") or c == pred_col]].copy()
    pred = base.pop(pred_col) if pred_col else majority
    base["response_pred"] = pred.to_numpy()
    base["correct"] = base["response_pred"] == base["response_true"]
    base["failure"] = [failure_text(t, p) for t, p in zip(base["response_true"], base["response_pred"],
                                                     strict=True)]
    for col in ("model_seconds", "total_seconds", "no_decision"):
        base.pop(col) if col in base else None
    return base


def with_baselines(model_rows: pd.DataFrame, majority_of: dict[str, str]) -> pd.DataFrame:
    """Add the gaze-rule and majority rows for the sessions of the first method."""
    first = model_rows[model_rows["method"] == model_rows["method"].iloc[0]]
    gaze = baseline_rows(first, "gaze_rule_pred", None).assign(method="gaze_rule")
    maj = baseline_rows(first, None, first["session"].map(majority_of)).assign(method="majority")
    return pd.concat([model_rows, gaze, maj], ignore_index=True)


def tables(df: pd.DataFrame) -> dict[str, Any]:
    return {"averaging": AVERAGING,
            "methods": {m: table_one(g) for m, g in df.groupby("method", sort=False)}}


def method_predictions(method: LoadedModel | LlmMethod, log: SessionLog) -> list[Prediction]:
    """A method's decisions on a log, one per utterance: the model's streaming
    predictions, or the LLM's answers."""
    if isinstance(method, LlmMethod):
        return list(method.predictions(log))
    return list(predict_log(method, log))


def evaluate_logs(lm: LoadedModel, paths: list[str], llm: LlmMethod | None = None,
                  ) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Table I on annotated logs: the model, with ``llm`` the LLM beside it (both timed
    in the same run, one log after the other), the gaze rule and the majority class."""
    from tqdm import tqdm

    frames, majority_of = [], {}
    logs = find_logs(paths)
    if not logs:
        raise InputError("no session logs given", " ".join(paths))
    opened = [SessionLog(p) for p in logs]
    for log in opened:  # refuse misfits before any work
        lm.check_fits(log.info, log.where)
        if not log.has_annotations:
            raise InputError("the log has no annotations to score against", log.where,
                             "evaluate on annotated logs; replay shows unannotated ones")
    llm_frames = []
    for log in tqdm(opened, desc="eval", unit="log", leave=False):
        df = score_session(log, method_predictions(lm, log)).assign(method=lm.name)
        majority_of[df["session"].iloc[0] if len(df) else ""] = class_name(
            lm.classes[lm.priors.majority_class()], slot_ids(log.info))
        frames.append(df)
        if llm is not None:
            llm_frames.append(score_session(log, method_predictions(llm, log))
                              .assign(method=llm.name))
    df = with_baselines(pd.concat(frames + llm_frames, ignore_index=True), majority_of)
    extra = {} if llm is None else {"llm": {"model": llm.name, "where": llm.chat.where,
                                            "prompt": llm.template.name,
                                            "prompt_sha256": llm.template.sha256,
                                            "answers": llm.stats.line()}}
    return df, {**tables(df), "model": str(lm.path), "logs": len(logs), **extra}


__all__ = ["evaluate_logs", "method_predictions", "score_session", "table_one", "tables",
           "with_baselines"]
