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
from typing import TYPE_CHECKING, Any

import numpy as np

from mhri_replay.core.errors import ModelError
from mhri_replay.core.threads import compute_threads
from mhri_replay.core.vocabulary import MAX_HUMANS, N_SLOTS
from mhri_replay.inputs.dataset import SessionData
from mhri_replay.inputs.encoders import HFFrozenVideo, TextEncoder, text_features, video_features
from mhri_replay.inputs.session import CAMERAS, UNKNOWN_SPEAKER, SessionInputs, mouth_motion
from mhri_replay.inputs.vad import N_AUDIO, SpeechActivity, speech_activity
from mhri_replay.logs.format import SessionInfo
from mhri_replay.logs.reader import SessionLog, UtteranceWindow
from mhri_replay.model.checkpoint import LoadedModel
from mhri_replay.model.config import ModelConfig
from mhri_replay.model.streaming import StreamingStep, sigmoid, softmax

if TYPE_CHECKING:
    import torch

    from mhri_replay.model.network import UtteranceContext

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


def session_inputs(data: SessionData, text: TextEncoder, video: HFFrozenVideo | None,
                   ) -> dict[str, torch.Tensor]:
    """A cached session's model inputs (T utterances): video (T, 2, K, H, W) uint8 frames
    or (T, Nv, Dv) frozen features, heads (T, 2, P, K, c, c), text (T, Dt), timing
    (T, 4), is_robot (T,), known_speaker (T,), cues (T, N_CUES), named (T, P), audio
    (T, N_AUDIO), mouth (T, P) and video_absent (a 0-d bool)."""
    import torch

    if video is None:
        frames = torch.from_numpy(data.frames)
    else:
        frames = torch.from_numpy(video_features(data.path, data.fingerprint, video))
    return {"video": frames, "heads": torch.from_numpy(data.heads),
            "text": torch.from_numpy(text_features(data.texts, data.path, data.fingerprint, text)),
            "timing": torch.from_numpy(data.timing), "is_robot": torch.from_numpy(data.is_robot),
            "known_speaker": torch.from_numpy(data.known_speaker),
            "cues": torch.from_numpy(data.cues), "named": torch.from_numpy(data.named),
            "audio": torch.from_numpy(data.audio), "mouth": torch.from_numpy(mouth_motion(data.heads)),
            "faces": torch.from_numpy(data.faces), "video_absent": torch.tensor(data.video_absent)}


def model_reads(cfg: ModelConfig) -> frozenset[str]:
    """The keys of ``session_inputs`` a model with this config reads: streaming computes
    only these (the mouth motion of a model without mouth cues costs 0.04 ms a decision,
    the hashed text of a model without text 0.03 ms)."""
    keys = {"timing", "is_robot", "known_speaker", "cues", "named", "video_absent"}
    for used, names in ((cfg.use_text, ("text",)),
                        (cfg.use_video and cfg.video != "none", ("video",)),
                        (cfg.use_video and cfg.people == "crops", ("heads",)),
                        (cfg.use_video and cfg.people == "faces", ("faces",)),
                        (cfg.audio_cues, ("audio",)), (cfg.mouth_cues, ("mouth",))):
        if used:
            keys.update(names)
    return frozenset(keys)


def people_of(cfg: ModelConfig, x: dict[str, Any]) -> Any:
    """The people input the model reads (a tensor or an array, as ``x`` holds them): head
    crops or face features (``model_reads``); None where ``x`` has none."""
    return x.get("faces" if cfg.people == "faces" else "heads")


def context_of(x: dict[str, torch.Tensor]) -> UtteranceContext:
    """The UtteranceContext of batched inputs: known_speaker (B, T), cues (B, T, N_CUES),
    named (B, T, P), video_absent (B,), audio (B, T, N_AUDIO), mouth (B, T, P)."""
    from mhri_replay.model.network import UtteranceContext

    return UtteranceContext(x["known_speaker"].long(), x["cues"].float(), x["named"].float(),
                            x["video_absent"].bool(), x["audio"].float(), x["mouth"].float())


class StreamingPredictor:
    """One per session; feed it the session's utterance windows in order.
    ``hide_speaker`` leaves the transcript's speaker out (the speaker-unknown condition);
    ``speech`` is the log's voice activity (``vad.speech_activity``), which a model with
    audio cues reads (None: no microphone)."""

    def __init__(self, lm: LoadedModel, info: SessionInfo, where: str = "",
                 hide_speaker: bool = False, speech: SpeechActivity | None = None):
        lm.check_fits(info, where or info.session_id)
        self.lm = lm
        self.hide_speaker = hide_speaker
        self.reads = model_reads(lm.config)
        # the frames are decoded for the video, the head crops and the mouths alone
        self.make_inputs = SessionInputs(info, lm.frames, where, speech,
                                         decode=bool(self.reads & {"video", "heads", "mouth"}))
        self.ids = self.make_inputs.ids
        self.n = len(self.ids)
        # Classes naming slots the session does not fill are impossible (class_mask); they
        # get placeholder names so that the names line up with the model's classes.
        self.names = lm.class_names(self.ids + [f"slot {k}" for k in range(self.n, N_SLOTS)])
        self.slot_mask, self.class_mask = session_masks(self.n - 1, lm.classes)
        self.valid = [k for k, ok in enumerate(self.class_mask.tolist()) if ok]
        self.stepper = StreamingStep(lm.folded, self.slot_mask, self.class_mask,
                                     self.make_inputs.video_absent, lm.config)
        self.position = 0

    def inputs(self, window: UtteranceWindow) -> dict[str, np.ndarray]:
        """One utterance's model inputs, as ``session_inputs`` gives them for row t (as
        arrays): the keys the model reads (``model_reads``), no others."""
        x, reads = self.make_inputs(window), self.reads
        out = {"timing": x.timing, "is_robot": np.asarray(x.is_robot),
               "known_speaker": np.asarray(x.speaker), "cues": x.cues, "named": x.named,
               "video_absent": np.asarray(self.make_inputs.video_absent)}
        if "video" in reads:
            out["video"] = (self.lm.video.encode_window(window)  # (Nv, Dv)
                            if self.lm.video is not None else x.frames)  # (2, K, H, W)
        if "heads" in reads:
            out["heads"] = x.heads
        if "faces" in reads:
            out["faces"] = x.faces
        if "text" in reads:
            out["text"] = self.lm.text.encode([x.text])[0]
        if "audio" in reads:
            out["audio"] = x.audio
        if "mouth" in reads:
            out["mouth"] = mouth_motion(x.heads)
        return out

    def step(self, window: UtteranceWindow) -> Prediction:
        t0 = time.perf_counter()
        x = self.inputs(window)
        return self.step_inputs(window.utterance.id, x, time.perf_counter() - t0)

    def model_cues(self, x: dict[str, np.ndarray]) -> np.ndarray:
        """(n_cues,) the cue vector the model reads, as ``UtteranceContext.model_cues``
        makes it in training: the text cues, then the audio cues and the mouth motion
        (none from a placeholder video) where the model reads them, zeros where the
        log has none."""
        cfg, cues = self.lm.config, np.asarray(x["cues"], np.float32)
        if not (cfg.audio_cues or cfg.mouth_cues):
            return cues
        parts = [cues]
        if cfg.audio_cues:
            parts.append(np.asarray(x["audio"], np.float32) if "audio" in x
                         else np.zeros(N_AUDIO, np.float32))
        if cfg.mouth_cues:
            mouth = (np.asarray(x["mouth"], np.float32) if "mouth" in x
                     else np.zeros(MAX_HUMANS, np.float32))
            parts.append(mouth * np.float32(not self.make_inputs.video_absent))
        return np.concatenate(parts)

    def step_inputs(self, utterance_id: str, x: dict[str, np.ndarray | torch.Tensor],
                    extract_seconds: float = 0.0) -> Prediction:
        """One step from one utterance's inputs (the keys of ``inputs``; others unread)."""
        if self.position >= self.lm.config.n_positions:
            raise ModelError(f"utterance '{utterance_id}' is number {self.position + 1}; model "
                             f"'{self.lm.name}' holds at most {self.lm.config.n_positions} "
                             "utterances a session (n_positions)", self.make_inputs.where,
                             "split the session into shorter logs")
        t0 = time.perf_counter()
        speaker = UNKNOWN_SPEAKER if self.hide_speaker else int(x["known_speaker"])
        video, text = (np.asarray(x[k]) if k in self.reads else None for k in ("video", "text"))
        people = people_of(self.lm.config, {k: v for k, v in x.items() if k in self.reads})
        heads = None if people is None else np.asarray(people)
        out = self.stepper(video, text, np.asarray(x["timing"]), bool(x["is_robot"]), heads,
                           speaker, self.model_cues(x), np.asarray(x["named"]))
        p_spk = softmax(out["speaker_logits"])  # (S,)
        p_lis = sigmoid(out["listener_logits"])  # (S,)
        p_rsp = softmax(out["response_logits"])  # (R,)
        scene, resp = out["scene_feature"], out["response_feature"]
        model_s = time.perf_counter() - t0
        index, self.position = self.position, self.position + 1
        best = max(self.valid, key=lambda k: p_rsp[k])
        respond_to = tuple(sorted(self.ids[s] for s in self.lm.classes[best]))
        return Prediction(
            utterance_id, index,
            {self.ids[s]: float(p_spk[s]) for s in range(self.n)},
            {self.ids[s]: float(p_lis[s]) for s in range(self.n)},
            {self.names[k]: float(p_rsp[k]) for k in self.valid},
            self.ids[int(np.argmax(p_spk[: self.n]))],
            tuple(self.ids[s] for s in range(self.n) if p_lis[s] > 0.5),
            bool(respond_to), respond_to, scene, resp, model_s, model_s + extract_seconds)


def predict_log(lm: LoadedModel, log: SessionLog, hide_speaker: bool = False,
                speech: SpeechActivity | None = None) -> Iterator[Prediction]:
    """Stream a log's utterance windows through a fresh StreamingPredictor (timed with
    feature extraction); ``speech``: the log's voice activity where the caller has it."""
    # Voice activity only for a model that reads it: the others decide as they did before
    # it existed, and need no readable microphone.
    if not lm.config.audio_cues:
        speech = None
    elif speech is None:
        speech = speech_activity(log)
    predictor = StreamingPredictor(lm, log.info, log.where, hide_speaker, speech)
    n, limit = len(log.utterances), lm.config.n_positions
    if n > limit:  # refused before any work, not at utterance limit + 1
        raise ModelError(f"the log has {n} utterances; model '{lm.name}' holds at most {limit} "
                         "utterances a session (n_positions)", log.where,
                         "split the session into shorter logs")
    with compute_threads(STREAMING_THREADS):
        for window in log.windows(CAMERAS):
            yield predictor.step(window)


def predict_session(lm: LoadedModel, data: SessionData, info: SessionInfo,
                    hide_speaker: bool = False) -> list[Prediction]:
    """Streaming predictions of a cached session: the same inputs as ``predict_log``
    gives, from the cache (model time only; ``total_seconds`` is NaN, not timed)."""
    x = session_inputs(data, lm.text, lm.video)
    absent = x.pop("video_absent")
    sp = StreamingPredictor(lm, info, data.path, hide_speaker)
    with compute_threads(STREAMING_THREADS):
        return [sp.step_inputs(uid, {**{k: v[t] for k, v in x.items()}, "video_absent": absent},
                               float("nan"))
                for t, uid in enumerate(data.utterance_ids)]


__all__ = ["Prediction", "StreamingPredictor", "context_of", "masks", "model_reads", "predict_log",
           "predict_session", "session_inputs", "session_masks", "compute_threads"]
