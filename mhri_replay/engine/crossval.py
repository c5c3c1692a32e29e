"""Cross-validation grouped by session: the paper's Table I and its ablation.

Each variant (the full model, one modality, the ablation (a)-(e)) is trained on k-1
folds of sessions and streamed over the held-out fold; the rows of all folds make
one table, beside the gaze if-then rule and the majority class of each training set.
A session is a group: its utterances never fall into two folds. Every variant is
scored twice on the same folds: with the transcript's speaker as the model's input
(method ``NAME``) and with it hidden (``NAME:speaker_unknown``).
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from mhri_replay.core.errors import InputError
from mhri_replay.engine.evaluate import majority_name, score_session, tables, with_baselines
from mhri_replay.inputs.dataset import SessionData
from mhri_replay.inputs.encoders import HFFrozenVideo, TextEncoder
from mhri_replay.inputs.session import FrameConfig
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.config import ModelConfig
from mhri_replay.model.predict import predict_session

if TYPE_CHECKING:  # training imports torch: only where a fold is trained
    from mhri_replay.engine.train import TrainConfig
    from mhri_replay.model.losses import LossConfig

# Ablation and modality variants: (ModelConfig fields replaced, LossConfig fields replaced).
# (f) of the paper's ablation is the full model.
VARIANTS: dict[str, tuple[dict, dict]] = {
    "full": ({}, {}),
    "text_only": ({"use_video": False}, {}),
    "video_only": ({"use_text": False}, {}),
    "a_single_task": ({}, {"multitask": False, "kl_speaker": False, "kl_response": False}),
    "b_single_task_kl_r": ({}, {"multitask": False, "kl_speaker": False}),
    "c_multitask_no_kl": ({}, {"kl_speaker": False, "kl_response": False}),
    "d_multitask_kl_s": ({}, {"kl_response": False}),
    "e_multitask_kl_r": ({}, {"kl_speaker": False}),
}
VARIANT_LABELS = {
    "full": "model (f): multi-task + KL_s + KL_r",
    "text_only": "model, text only",
    "video_only": "model, video only",
    "a_single_task": "(a) single-task, no KL",
    "b_single_task_kl_r": "(b) single-task + KL_r",
    "c_multitask_no_kl": "(c) multi-task, no KL",
    "d_multitask_kl_s": "(d) multi-task + KL_s",
    "e_multitask_kl_r": "(e) multi-task + KL_r",
}


SPEAKER_UNKNOWN = ":speaker_unknown"  # suffix of a method scored without the transcript's speaker


def method_label(method: str) -> str:
    if method.endswith(SPEAKER_UNKNOWN):
        name = method.removesuffix(SPEAKER_UNKNOWN)
        return f"{VARIANT_LABELS.get(name, name)}, speaker unknown"
    return VARIANT_LABELS.get(method, method)


def folds_of(n: int, k: int, seed: int) -> list[np.ndarray]:
    """k folds of session indices (a session is a group: never split)."""
    if not 2 <= k <= n:
        raise InputError(
            f"--folds {k} with {n} sessions", "--folds", "use 2..number of sessions folds"
        )
    return np.array_split(np.random.default_rng(seed).permutation(n), k)


def cross_validate(
    sessions: list[SessionData],
    frames: FrameConfig,
    text: TextEncoder,
    video: HFFrozenVideo | None,
    tc: TrainConfig,
    lc: LossConfig,
    folds: int,
    variants: list[str],
    progress: bool,
    base: ModelConfig | None = None,
    jobs: int = 1,
    also: list[SessionData] | None = None,
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Per-utterance CV predictions of each variant (column ``method``, ``fold``) with the
    gaze rule and the majority class, and their tables. Test sessions stream from their
    cached arrays, so the times are model-only (``eval`` on logs times extraction too).
    ``also``: sessions in every training fold, never held out (a simulated corpus beside
    real folds). ``jobs`` > 1 trains the folds in that many processes (each with
    ``tc.threads`` threads); the rows are the same as one process gives."""
    split = folds_of(len(sessions), folds, tc.seed)
    also = also or []
    tasks = [(name, f, test.tolist()) for name in variants for f, test in enumerate(split)]
    if jobs <= 1:
        results = [
            run_fold(sessions, frames, text, video, tc, lc, base, *task, progress, also)
            for task in tasks
        ]
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        from mhri_replay.engine.runner import capped_workers

        paths = [s.path for s in sessions]
        also_paths = [s.path for s in also]
        specs = (text.spec, "cnn" if video is None else video.spec)
        jobs = capped_workers(jobs, option="--jobs")
        with ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn")) as pool:
            results = list(
                pool.map(
                    _fold_in_process,
                    [(paths, frames, specs, tc, lc, base, *task, also_paths) for task in tasks],
                )
            )
    frames_out = [df for rows, _ in results for df in rows]
    majority_of = {
        k: v
        for (name, _, _), (_, maj) in zip(tasks, results, strict=True)
        if name == variants[0]
        for k, v in maj.items()
    }
    df = with_baselines(pd.concat(frames_out, ignore_index=True), majority_of)
    return df, {
        **tables(df),
        "folds": folds,
        "sessions": len(sessions),
        "also_trained_on": len(also),
    }


def run_fold(
    sessions: list[SessionData],
    frames: FrameConfig,
    text: TextEncoder,
    video: HFFrozenVideo | None,
    tc: TrainConfig,
    lc: LossConfig,
    base: ModelConfig | None,
    name: str,
    fold: int,
    test: list[int],
    progress: bool = False,
    also: list[SessionData] | None = None,
) -> tuple[list[pd.DataFrame], dict[str, str]]:
    """One variant on one fold: trained on the other sessions (and ``also``), scored on
    ``test`` with the transcript's speaker and without it; and the majority class of
    each test session."""
    model_over, loss_over = VARIANTS[name]
    held_out = set(test)
    train = [s for i, s in enumerate(sessions) if i not in held_out] + list(also or [])
    from mhri_replay.engine.train import fit

    loaded = fit(
        train,
        frames,
        text,
        video,
        tc,
        replace(lc, **loss_over),
        replace(base or ModelConfig(), **model_over),
        name=name,
        desc=f"{name} fold {fold + 1}",
        progress=progress,
    )
    rows, majority_of = [], {}
    for i in test:
        info = SessionLog(sessions[i].path).info
        known = score_session(
            SessionLog(sessions[i].path),
            predict_session(loaded, sessions[i], info),
        ).assign(method=name, fold=fold)
        hidden = predict_session(loaded, sessions[i], info, hide_speaker=True)
        rows += [
            known,
            score_session(SessionLog(sessions[i].path), hidden).assign(
                method=name + SPEAKER_UNKNOWN, fold=fold
            ),
        ]
        majority_of[known["session"].iloc[0] if len(known) else ""] = majority_name(
            loaded, sessions[i].ids
        )
    return rows, majority_of


def _fold_in_process(args: tuple) -> tuple[list[pd.DataFrame], dict[str, str]]:
    from mhri_replay.inputs.dataset import load_session
    from mhri_replay.inputs.encoders import text_encoder, video_encoder

    paths, frames, (text_spec, video_spec), tc, lc, base, name, fold, test, also = args
    sessions = [load_session(p, frames) for p in paths]  # cached: the order is the caller's
    return run_fold(
        sessions,
        frames,
        text_encoder(text_spec),
        video_encoder(video_spec, frames.frames_per_camera),
        tc,
        lc,
        base,
        name,
        fold,
        test,
        also=[load_session(p, frames) for p in also],
    )


__all__ = [
    "SPEAKER_UNKNOWN",
    "VARIANTS",
    "VARIANT_LABELS",
    "cross_validate",
    "folds_of",
    "method_label",
]
