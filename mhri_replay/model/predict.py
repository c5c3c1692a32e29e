"""The model's inputs as tensors, and streaming predictions: one decision per utterance.

``StreamingPredictor`` keeps the causal transformer's keys and values, so utterance
n costs one step whatever n is, and uses utterances 1..n only; the step is
``streaming.StreamingStep``, the model's computation folded for one utterance. Its inputs come from
``inputs.SessionInputs``, the path the training cache takes too; ``session_inputs``
gives the same tensors for a whole cached session (training, cross-validation).
``model_seconds`` is the trained network's time for the step (the SmallCNN
included, as it is part of the model); ``total_seconds`` adds the feature
extraction: JPEG decoding and downsampling, the text encoder and a frozen video
encoder if the model uses one.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mhri_replay.core.threads import compute_threads
from mhri_replay.core.vocabulary import N_SLOTS
from mhri_replay.inputs import contract as C
from mhri_replay.inputs.dataset import SessionData, model_inputs
from mhri_replay.inputs.encoders import HFFrozenVideo, TextEncoder
from mhri_replay.inputs.session import CAMERAS, UNKNOWN_SPEAKER, SessionInputs
from mhri_replay.inputs.vad import SpeechActivity, speech_activity
from mhri_replay.logs.format import SessionInfo
from mhri_replay.logs.reader import SessionLog, UtteranceWindow
from mhri_replay.model.checkpoint import LoadedModel
from mhri_replay.model.config import ModelConfig
from mhri_replay.model.streaming import StreamingStep, sigmoid, softmax

if TYPE_CHECKING:
    import torch


# One decision is a few small ops and 160x120 images: a second thread only adds
# synchronisation, which on shared cores costs milliseconds a step (0.3 s for a
# 3-minute session on one thread against 1.3-2.5 s on two).
STREAMING_THREADS = 1


@dataclass
class Prediction:
    utterance_id: str
    index: int
    speaker_probs: dict[str, float]
    listener_probs: dict[str, float]
    response_probs: dict[str, float]
    speaker: str | None  # None: a method that does not recognise the speaker (an LLM)
    listeners: tuple[str, ...]
    respond: bool
    respond_to: tuple[str, ...]
    scene_feature: np.ndarray | None  # (D,) float32; None: a method without fused features
    response_feature: np.ndarray | None  # (D,) float32
    model_seconds: float
    total_seconds: float
    error: str = ""  # why the method gave no decision (an LLM's failed answer); "" when it did


def session_masks(n_humans: int, classes: list[tuple[int, ...]]) -> tuple[np.ndarray, np.ndarray]:
    """(S,) present slots and (R,) possible response classes of a session, bool."""
    slot_mask = np.zeros(N_SLOTS, dtype=bool)
    slot_mask[: 1 + n_humans] = True
    class_mask = np.array([all(s <= n_humans for s in c) for c in classes], dtype=bool)
    return slot_mask, class_mask


def masks(n_humans: int, classes: list[tuple[int, ...]]) -> tuple[torch.Tensor, torch.Tensor]:
    """``session_masks`` as tensors, for the network."""
    import torch

    slot_mask, class_mask = session_masks(n_humans, classes)
    return torch.from_numpy(slot_mask), torch.from_numpy(class_mask)


def session_inputs(
    data: SessionData,
    text: TextEncoder,
    video: HFFrozenVideo | None,
) -> dict[str, torch.Tensor]:
    """A cached session's model inputs (``contract.INPUTS``, T utterances) as tensors:
    ``dataset.model_inputs``."""
    import torch

    return {k: torch.from_numpy(v) for k, v in model_inputs(data, text, video).items()}


def model_reads(cfg: ModelConfig) -> frozenset[str]:
    """The inputs (``contract.INPUTS``) a model with this config reads
    (``contract.Input.enabled``): streaming computes only these (the mouth motion of a
    model without mouth cues costs 0.04 ms a decision, the hashed text of a model without
    text 0.03 ms)."""
    return C.reads(cfg)


class StreamingPredictor:
    """One per session; feed it the session's utterance windows in order.
    ``hide_speaker`` leaves the transcript's speaker out (the speaker-unknown condition);
    ``speech`` is the log's voice activity (``vad.speech_activity``), which a model with
    audio cues reads (None: no microphone)."""

    def __init__(
        self,
        loaded: LoadedModel,
        info: SessionInfo,
        where: str = "",
        hide_speaker: bool = False,
        speech: SpeechActivity | None = None,
    ):
        loaded.check_fits(info, where or info.session_id)
        self.loaded = loaded
        self.hide_speaker = hide_speaker
        self.reads = model_reads(loaded.config)
        # the frames are decoded for the video, the head crops and the mouths alone
        self.make_inputs = SessionInputs(
            info,
            loaded.frames,
            where,
            speech,
            decode=bool(self.reads & {C.VIDEO, C.HEADS, C.MOUTH}),
        )
        self.ids = self.make_inputs.ids
        self.n = len(self.ids)
        # Classes naming slots the session does not fill are impossible (class_mask); they
        # get placeholder names so that the names line up with the model's classes.
        self.names = loaded.class_names(self.ids + [f"slot {k}" for k in range(self.n, N_SLOTS)])
        self.slot_mask, self.class_mask = session_masks(self.n - 1, loaded.classes)
        self.valid = [k for k, ok in enumerate(self.class_mask.tolist()) if ok]
        self.stepper = StreamingStep(
            loaded.folded,
            self.slot_mask,
            self.class_mask,
            self.make_inputs.video_absent,
            loaded.config,
        )
        self.session = C.session_values(self.make_inputs)  # the per-session inputs
        self.position = 0

    def inputs(self, window: UtteranceWindow) -> dict[str, np.ndarray]:
        """One utterance's model inputs, as ``session_inputs`` gives them for row t (as
        arrays): the keys the model reads (``model_reads``), no others."""
        x, reads = self.make_inputs(window), self.reads
        out = {**C.utterance_row(x, C.needed(reads)), **self.session}
        if C.VIDEO in reads and self.loaded.video is not None:
            out[C.VIDEO] = self.loaded.video.encode_window(window)  # (Nv, Dv)
        if C.TEXT in reads:
            out[C.TEXT] = self.loaded.text.encode([x.text])[0]
        out.update(C.derived(out, reads))
        return {k: v for k, v in out.items() if k in reads}

    def step(self, window: UtteranceWindow) -> Prediction:
        t0 = time.perf_counter()
        x = self.inputs(window)
        return self.step_inputs(window.utterance.id, x, time.perf_counter() - t0)

    def step_inputs(
        self,
        utterance_id: str,
        x: dict[str, np.ndarray | torch.Tensor],
        extract_seconds: float = 0.0,
    ) -> Prediction:
        """One step from one utterance's inputs (the keys of ``inputs``; others unread)."""
        C.check_length(self.position + 1, self.loaded.config.n_positions, self.make_inputs.where)
        t0 = time.perf_counter()
        x = {k: np.asarray(v) for k, v in x.items() if k in self.reads}
        if self.hide_speaker:
            x[C.KNOWN_SPEAKER] = np.asarray(UNKNOWN_SPEAKER)
        out = self.stepper(x)
        p_spk = softmax(out["speaker_logits"])  # (S,)
        p_lis = sigmoid(out["listener_logits"])  # (S,)
        p_rsp = softmax(out["response_logits"])  # (R,)
        scene, resp = out["scene_feature"], out["response_feature"]
        model_s = time.perf_counter() - t0
        index, self.position = self.position, self.position + 1
        best = max(self.valid, key=lambda k: p_rsp[k])
        respond_to = tuple(sorted(self.ids[s] for s in self.loaded.classes[best]))
        return Prediction(
            utterance_id,
            index,
            {self.ids[s]: float(p_spk[s]) for s in range(self.n)},
            {self.ids[s]: float(p_lis[s]) for s in range(self.n)},
            {self.names[k]: float(p_rsp[k]) for k in self.valid},
            self.ids[int(np.argmax(p_spk[: self.n]))],
            tuple(self.ids[s] for s in range(self.n) if p_lis[s] > 0.5),
            bool(respond_to),
            respond_to,
            scene,
            resp,
            model_s,
            model_s + extract_seconds,
        )


def predict_log(
    loaded: LoadedModel,
    log: SessionLog,
    hide_speaker: bool = False,
    speech: SpeechActivity | None = None,
) -> Iterator[Prediction]:
    """Stream a log's utterance windows through a fresh StreamingPredictor (timed with
    feature extraction); ``speech``: the log's voice activity where the caller has it."""
    # Voice activity only for a model that reads it: the others decide as they did before
    # it existed, and need no readable microphone.
    if not loaded.config.audio_cues:
        speech = None
    elif speech is None:
        speech = speech_activity(log)
    predictor = StreamingPredictor(loaded, log.info, log.where, hide_speaker, speech)
    # refused before any work, not at utterance n_positions + 1
    C.check_length(len(log.utterances), loaded.config.n_positions, log.where)
    with compute_threads(STREAMING_THREADS):
        for window in log.windows(CAMERAS):
            yield predictor.step(window)


def predict_session(
    loaded: LoadedModel, data: SessionData, info: SessionInfo, hide_speaker: bool = False
) -> list[Prediction]:
    """Streaming predictions of a cached session: the same inputs as ``predict_log``
    gives, from the cache (model time only; ``total_seconds`` is NaN, not timed)."""
    x = session_inputs(data, loaded.text, loaded.video)
    once = C.per_session()
    sp = StreamingPredictor(loaded, info, data.path, hide_speaker)
    with compute_threads(STREAMING_THREADS):
        return [
            sp.step_inputs(uid, {k: v if k in once else v[t] for k, v in x.items()}, float("nan"))
            for t, uid in enumerate(data.utterance_ids)
        ]


__all__ = [
    "Prediction",
    "StreamingPredictor",
    "masks",
    "model_reads",
    "predict_log",
    "predict_session",
    "session_inputs",
    "session_masks",
    "compute_threads",
]
