"""The replayer: session logs streamed through a model, utterance by utterance, into Rerun.

Each log streams through the model as the robot met it; the recording shows both
cameras, the transcript, truth against prediction for the speaker, the listeners and
the response decision, the failures, and t-SNE maps of the fused features placed in
the model's reference map. ``replay()`` does the work and returns the .rrd path; the
``replay`` command (``mhri_replay.apps.replay``) parses the command line and calls it.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import click
import numpy as np

from mhri_replay.core.constants import TSNE_MAPS
from mhri_replay.core.errors import InputError
from mhri_replay.core.outputs import atomic_path, check_output
from mhri_replay.core.vocabulary import (
    FAILURE_KINDS,
    GAZE_CATEGORIES,
    GAZE_CATEGORY_NAMES,
    N_SLOTS,
    NO_DECISION,
    failure_kind,
    response_name,
)
from mhri_replay.engine.evaluate import method_predictions, score_session
from mhri_replay.engine.replay_records import ReplayedUtterance, SessionReplay, TsneMap
from mhri_replay.inputs.session import slot_ids
from mhri_replay.llm.method import LlmMethod
from mhri_replay.logs.reader import SessionLog, find_logs
from mhri_replay.model.checkpoint import LoadedModel, load_checkpoint
from mhri_replay.model.predict import Prediction
from mhri_replay.model.tsne import place

if TYPE_CHECKING:
    import pandas as pd



RESULT_SUFFIXES = (".parquet", ".csv")


T = TypeVar("T")


def open_logs(paths: Sequence[str | Path], echo=click.echo) -> list[SessionLog]:
    """Open every log (folders expand to their .mcap files), saying what is partial."""
    logs = [SessionLog(p) for p in find_logs(paths)]
    for log in logs:
        for w in log.warnings:
            echo(f"warning: {log.where}: {w}; replaying what it holds", err=True)
        if not log.has_annotations:
            echo(f"note: {log.where}: the log has no annotations; the replay shows "
                 f"predictions alone", err=True)
    return logs


def _class_names(model: LoadedModel, ids: list[str]) -> tuple[list[str], list[str]]:
    """Class names of the two t-SNE maps: speaker slots, and the model's response classes
    (slots this session does not fill are named by number)."""
    slots = ids + [f"slot {k}" for k in range(len(ids), N_SLOTS)]
    return slots, model.class_names(slots)


def _tsne_maps(model: LoadedModel, log: SessionLog, utts: list[ReplayedUtterance],
               preds: list[Prediction], seed: int) -> dict[str, TsneMap]:
    """Place the session's fused features in the checkpoint's reference maps."""
    ref = model.reference
    if not ref or not preds:
        return {}
    speaker_names, response_names = _class_names(model, slot_ids(log.info))
    true_speaker = [u.annotation.speaker if u.annotation else u.speaker for u in utts]
    true_response = [u.true_response or u.response for u in utts]
    labels = {"scene": [speaker_names.index(s) for s in true_speaker],
              "response": [response_names.index(r) for r in true_response]}
    feats = {"scene": np.stack([p.scene_feature for p in preds]),  # (T, D)
             "response": np.stack([p.response_feature for p in preds])}  # (T, D)
    out = {}
    for name in TSNE_MAPS:
        ref_feats = np.asarray(ref[f"{name}_features"])  # (N, D)
        ref_emb = np.asarray(ref[f"{name}_embedding"])  # (N, 2)
        out[name] = TsneMap(
            classes=speaker_names if name == "scene" else response_names,
            reference=ref_emb, reference_labels=np.asarray(ref[f"{name}_labels"]),
            points=place(ref_feats, ref_emb, feats[name], seed=seed),  # (T, 2)
            labels=np.asarray(labels[name], dtype=np.int64))
    return out


def replay_session(model: LoadedModel | LlmMethod, log: SessionLog, seed: int = 0,
                   tsne: bool = True) -> tuple[SessionReplay, pd.DataFrame | None]:
    """Stream one log through the model (or the LLM method); returns what to record and
    its scores (None for a log without annotations). ``tsne``: place the utterances in
    the reference maps (a model's only: an LLM has no fused features)."""
    model.check_fits(log.info, log.where)
    preds = method_predictions(model, log)
    utterances, annotations = log.labels()
    scores = score_session(log, preds) if annotations else None
    if scores is not None and scores.empty:
        scores = None  # only robot turns annotated: nothing to score
    failures = {} if scores is None else dict(zip(scores.utterance_id, scores.failure,
                                                  strict=True))
    gaze = {} if scores is None else dict(zip(scores.utterance_id, scores.gaze_category,
                                              strict=True))
    utts = [ReplayedUtterance(
        index=p.index, utterance=utterances[p.index],
        annotation=annotations.get(p.utterance_id), speaker_probs=p.speaker_probs,
        listener_probs=p.listener_probs, response_probs=p.response_probs, speaker=p.speaker,
        listeners=tuple(p.listeners),
        response=NO_DECISION if p.error else response_name(p.respond_to),
        failure=str(failures.get(p.utterance_id) or (f"no decision: {p.error}" if p.error
                                                     else "")),
        gaze_category=gaze.get(p.utterance_id))
        for p in preds]
    replay = SessionReplay(log, utts, model=model.name)
    if tsne and isinstance(model, LoadedModel):
        replay.tsne = _tsne_maps(model, log, utts, preds, seed)
    return replay, scores


def write_rrd_parts(items: Sequence[T], out: Path, write: Callable[[str, T], None],
                    inputs: Sequence[str | Path] = (), where: str = "--save") -> Path:
    """``write(part_path, item)`` records each item to its own .rrd; the parts are merged
    into ``out``, one recording each, through ``mhri_replay.core.outputs``. The parts live in
    a temporary folder next to ``out`` until merged, and go with it on any failure."""
    from mhri_replay.viz.viewer import merge

    real = check_output(out, inputs, where)
    with tempfile.TemporaryDirectory(dir=real.parent, prefix=".mhri-replay-") as tmp, \
            atomic_path(out, inputs, where) as dest:
        parts = [Path(tmp) / f"{i:03d}.rrd" for i in range(len(items))]
        for part, item in zip(parts, items, strict=True):
            write(str(part), item)
        merge(parts, dest)
    return out


def write_rrd(replays: Sequence[SessionReplay], out: Path, failures_only: bool = False,
              cameras: str = "auto") -> Path:
    """Write the sessions' recordings to ``out``, one recording per session; ``cameras``:
    "video" (an H.264 stream a camera), "jpeg" (the frames as logged) or "auto" (video
    for frames of 320 x 240 and larger: ``viz.video.camera_format``)."""
    from mhri_replay.viz.recording import save_session

    several = len(replays) > 1
    return write_rrd_parts(replays, out, lambda part, r: save_session(
                               r, part, failures_only, several, cameras),
                           [r.log.path for r in replays])


@dataclass
class ReplayResult:
    path: Path  # the Rerun recording
    sessions: list[SessionReplay]
    scores: pd.DataFrame | None  # scored utterances of the annotated logs; None if none is


def replay(logs: Sequence[SessionLog | str | Path],
           model: LoadedModel | LlmMethod | str | Path | None, out: str | Path,
           failures_only: bool = False, seed: int = 0, cameras: str = "auto") -> ReplayResult:
    """Replay ``logs`` through ``model`` (a path, or None for the default model; or the
    LLM method) into the Rerun recording ``out``; ``cameras`` as ``write_rrd``."""
    import pandas as pd

    loaded = model if isinstance(model, LoadedModel | LlmMethod) else load_checkpoint(model)
    opened = [x if isinstance(x, SessionLog) else SessionLog(x) for x in logs]
    results = [replay_session(loaded, log, seed) for log in opened]
    scored = [scores for _, scores in results if scores is not None]
    sessions = [r for r, _ in results]
    return ReplayResult(write_rrd(sessions, Path(out), failures_only, cameras), sessions,
                        pd.concat(scored, ignore_index=True) if scored else None)


# -- summary and export ----------------------------------------------------------------
def results_frame(replays: Sequence[SessionReplay]) -> pd.DataFrame:
    """One row per utterance: transcript, truth (where annotated), prediction, failure."""
    import pandas as pd

    rows = []
    for r in replays:
        for u in r.utterances:
            a = u.annotation
            rows.append({
                "session": r.log.info.session_id, "log": str(r.log.path),
                "utterance_id": u.utterance.id, "index": u.index,
                "start_s": r.log.rel_s(u.utterance.start_ns),
                "end_s": r.log.rel_s(u.utterance.end_ns), "text": u.utterance.text,
                "speaker_true": a.speaker if a else None, "speaker_pred": u.speaker,
                "listeners_true": "+".join(sorted(a.listeners)) if a else None,
                "listeners_pred": "+".join(sorted(u.listeners)),
                "gaze_category": u.gaze_category, "response_true": u.true_response,
                "response_pred": u.response,
                "response_p": float(u.response_probs.get(u.response, np.nan)),
                "failure": u.failure,
            })
    return pd.DataFrame(rows)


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
    kinds = [failure_kind(t, p) for t, p in zip(wrong.response_true, wrong.response_pred,
                                                   strict=True)]
    for kind in FAILURE_KINDS:
        lines.append(f"{kind:<32} {kinds.count(kind):>5}")
    lines.append(f"{'total':<32} {len(wrong):>5}")
    return "\n".join(lines)


def export_results(df: pd.DataFrame, path: Path, inputs: Sequence[str | Path] = (),
                   where: str = "--export") -> Path:
    """Write the per-utterance rows as .parquet or .csv through ``mhri_replay.core.outputs``."""
    if path.suffix not in RESULT_SUFFIXES:
        raise InputError(f"cannot export to '{path.suffix}'", where,
                         f"use a file name ending in {' or '.join(RESULT_SUFFIXES)}")
    with atomic_path(path, inputs, where) as tmp:
        if path.suffix == ".parquet":
            df.to_parquet(tmp, index=False)
        else:
            df.to_csv(tmp, index=False)
    return path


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
