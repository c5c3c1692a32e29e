"""The replay's work: logs streamed through a method, utterance by utterance, into records.

Each log streams through the method as the robot met it (``engine.methods``); its
voice activity is computed once, for the method and the recording both; the rows of
the one result table (``engine.results``) score it; a network's fused features are
placed in its reference t-SNE maps. What comes out, ``SessionReplay``
(``engine.replay_records``), is what ``viz`` draws into a Rerun recording.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mhri_replay.core.constants import TOPIC_AUDIO, TSNE_MAPS
from mhri_replay.core.errors import LogError
from mhri_replay.core.vocabulary import (
    FAILURE_KINDS,
    GAZE_CATEGORIES,
    GAZE_CATEGORY_NAMES,
    N_SLOTS,
    NO_DECISION,
    failure_kind,
    response_name,
)
from mhri_replay.engine.methods import Method, as_method
from mhri_replay.engine.replay_records import ReplayedUtterance, SessionReplay, TsneMap
from mhri_replay.engine.results import result_rows, scored_rows
from mhri_replay.inputs.session import slot_ids
from mhri_replay.logs.reader import SessionLog, find_logs

if TYPE_CHECKING:
    import pandas as pd

    from mhri_replay.model.predict import Prediction


def _stderr(line: str, err: bool = True) -> None:
    import sys

    print(line, file=sys.stderr if err else sys.stdout)


def open_logs(
    paths: Sequence[str | Path],
    echo: Callable[..., None] = _stderr,
) -> list[SessionLog]:
    """Open every log (folders expand to their .mcap files), saying what is partial."""
    logs = [SessionLog(p) for p in find_logs(paths)]
    for log in logs:
        for w in log.warnings:
            echo(f"warning: {log.where}: {w}; replaying what it holds", err=True)
        if not log.has_annotations:
            echo(
                f"note: {log.where}: the log has no annotations; the replay shows "
                f"predictions alone",
                err=True,
            )
    return logs


def session_speech(log: SessionLog) -> tuple[Any, str]:
    """(the log's voice activity, "") or (None, why): None without a microphone."""
    if not log.topics.get(TOPIC_AUDIO):
        return None, ""
    from mhri_replay.inputs.vad import speech_activity

    try:
        return speech_activity(log), ""
    except LogError as e:
        return None, f"audio left out: {e}"


def _tsne_maps(
    method: Method,
    log: SessionLog,
    utts: list[ReplayedUtterance],
    preds: list[Prediction],
    seed: int,
) -> dict[str, TsneMap]:
    """Place the session's fused features in the method's reference maps."""
    from mhri_replay.model.tsne import place

    ref = method.reference
    if not ref or not preds or any(p.scene_feature is None for p in preds):
        return {}
    ids = slot_ids(log.info)
    speaker_names = ids + [f"slot {k}" for k in range(len(ids), N_SLOTS)]
    response_names = method.class_names(speaker_names)
    true_speaker = [u.annotation.speaker if u.annotation else u.speaker for u in utts]
    true_response = [u.true_response or u.response for u in utts]
    labels = {
        "scene": [speaker_names.index(s) for s in true_speaker],
        "response": [response_names.index(r) for r in true_response],
    }
    feats = {
        "scene": np.stack([p.scene_feature for p in preds]),  # (T, D)
        "response": np.stack([p.response_feature for p in preds]),
    }  # (T, D)
    out = {}
    for name in TSNE_MAPS:
        ref_feats = np.asarray(ref[f"{name}_features"])  # (N, D)
        ref_emb = np.asarray(ref[f"{name}_embedding"])  # (N, 2)
        out[name] = TsneMap(
            classes=speaker_names if name == "scene" else response_names,
            reference=ref_emb,
            reference_labels=np.asarray(ref[f"{name}_labels"]),
            points=place(ref_feats, ref_emb, feats[name], seed=seed),  # (T, 2)
            labels=np.asarray(labels[name], dtype=np.int64),
        )
    return out


def replay_session(
    method: Method,
    log: SessionLog,
    seed: int = 0,
    tsne: bool = True,
    speech: bool = True,
    by: Sequence[str] = (),
) -> tuple[SessionReplay, pd.DataFrame | None]:
    """Stream one log through ``method``; returns what to record and its scored rows
    (None for a log without annotations). ``tsne``: place the utterances in the
    method's reference maps (a network's only); ``speech``: compute the log's voice
    activity once, for the method and the recording."""
    method = as_method(method)
    method.check(log)
    activity, note = session_speech(log) if speech else (None, "")
    preds = list(method.predictions(log, activity))
    utterances, annotations = log.labels()
    rows = result_rows(log, preds, method.name, by)
    scores = scored_rows(rows) if annotations else None
    if scores is not None and scores.empty:
        scores = None  # only robot turns annotated: nothing to score
    scored = rows["scored"].astype(bool).to_list()
    failures = rows["failure"].to_list()
    gaze = rows["gaze_category"].to_list()
    utts = [
        ReplayedUtterance(
            index=p.index,
            utterance=utterances[p.index],
            annotation=annotations.get(p.utterance_id),
            speaker_probs=p.speaker_probs,
            listener_probs=p.listener_probs,
            response_probs=p.response_probs,
            speaker=p.speaker,
            listeners=tuple(p.listeners),
            response=NO_DECISION if p.error else response_name(p.respond_to),
            failure=str(failures[p.index] or "")
            if scored[p.index]
            else (f"no decision: {p.error}" if p.error else ""),
            gaze_category=gaze[p.index] if scored[p.index] else None,
        )
        for p in preds
    ]
    replay = SessionReplay(
        log,
        utts,
        model=method.name,
        rows=rows,
        speech=activity,
        speech_note=note,
        decides_only=not any(p.response_probs for p in preds),
    )
    if tsne:
        replay.tsne = _tsne_maps(method, log, utts, preds, seed)
    return replay, scores


def results_frame(replays: Sequence[SessionReplay]) -> pd.DataFrame:
    """The one result table of replayed sessions (``engine.results``)."""
    import pandas as pd

    return pd.concat([r.rows for r in replays], ignore_index=True)


def summary(scores: pd.DataFrame | None) -> str:
    """Accuracy by gaze category and failures by kind, as a plain-text table."""
    if scores is None or scores.empty:
        return "no annotated utterances: no accuracy to report"
    lines = [f"{'gaze category':<18} {'n':>5} {'accuracy':>9}"]
    for cat in GAZE_CATEGORIES:
        sel = scores[scores.gaze_category == cat]
        acc = f"{100 * sel.correct.mean():8.1f}%" if len(sel) else f"{'-':>9}"
        lines.append(f"{GAZE_CATEGORY_NAMES[cat]:<18} {len(sel):>5} {acc}")
    bare = scores[~scores.gaze_category.isin(GAZE_CATEGORIES)]  # e.g. a dialogue's turns
    acc = f"{100 * bare.correct.mean():8.1f}%" if len(bare) else f"{'-':>9}"
    lines.append(f"{'no gaze annotation':<18} {len(bare):>5} {acc}")
    lines.append(f"{'all':<18} {len(scores):>5} {100 * scores.correct.mean():8.1f}%")
    wrong = scores[~scores.correct.astype(bool)]
    lines.append("")
    lines.append(f"{'failures by kind':<32} {'n':>5}")
    kinds = [
        failure_kind(t, p) for t, p in zip(wrong.response_true, wrong.response_pred, strict=True)
    ]
    for kind in FAILURE_KINDS:
        lines.append(f"{kind:<32} {kinds.count(kind):>5}")
    lines.append(f"{'total':<32} {len(wrong):>5}")
    return "\n".join(lines)


def default_output(logs: Sequence[SessionLog]) -> Path:
    """Next to the first input, or in the current folder when that is not writable."""
    first = logs[0].path
    name = first.stem + (f"+{len(logs) - 1}" if len(logs) > 1 else "") + ".rrd"
    folder = first.parent
    probe = folder / f".{name}.probe"
    try:
        probe.touch()
        probe.unlink()
    except OSError:
        folder = Path.cwd()
    return folder / name


__all__ = [
    "default_output",
    "open_logs",
    "replay_session",
    "results_frame",
    "session_speech",
    "summary",
]
