"""What a replay holds: each utterance with its truth and the model's decision, and the
t-SNE maps; the records that ``replay`` makes and the viewer (``viz``) draws."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mhri_replay.core.vocabulary import response_name
from mhri_replay.logs.format import Annotation, Utterance
from mhri_replay.logs.reader import SessionLog


@dataclass(frozen=True)
class ReplayedUtterance:
    """An utterance, its annotation (if any), what the model said and what was wrong."""

    index: int
    utterance: Utterance
    annotation: Annotation | None
    speaker_probs: dict[str, float]
    listener_probs: dict[str, float]
    response_probs: dict[str, float]
    speaker: str | None  # None: the method does not recognise speakers (an LLM)
    listeners: tuple[str, ...]
    response: str  # predicted response class, named by vocabulary.response_name
    failure: str = ""  # "" when right or not scored
    gaze_category: str | None = None

    @property
    def true_response(self) -> str | None:
        a = self.annotation
        if a is None:
            return None
        return response_name(a.respond_to if a.respond else ())

    @property
    def hover(self) -> str:
        u = self.utterance
        return f"[{u.id}] {u.speaker or '?'}: {u.text}"


@dataclass
class TsneMap:
    """A reference map from the checkpoint, with the session's utterances placed in it."""

    classes: list[str]  # class id -> name
    reference: np.ndarray  # (N, 2)
    reference_labels: np.ndarray  # (N,) class ids
    points: np.ndarray  # (T, 2) the session's utterances
    labels: np.ndarray  # (T,) class ids: true class, predicted where not annotated


@dataclass
class SessionReplay:
    log: SessionLog
    utterances: list[ReplayedUtterance]
    tsne: dict[str, TsneMap] = field(default_factory=dict)  # keys from TSNE_MAPS
    model: str = ""  # the method's name, part of the recording id
    rows: Any = None  # the one result table's rows of the session (``engine.results``)
    speech: Any = None  # the log's voice activity (``inputs.vad.SpeechActivity``), computed
    # once for the method and the recording; None without a microphone
    speech_note: str = ""  # why the voice activity is left out, where it could not be read
    decides_only: bool = False  # the method gives decisions without probabilities

    @property
    def recording_id(self) -> str:
        return f"{self.log.info.session_id or self.log.path.stem}:{self.model}"

    @property
    def has_truth(self) -> bool:
        return any(u.annotation is not None for u in self.utterances)

    def context(self) -> set[int]:
        """Indices of the failures and the utterance before each (what led to it)."""
        failed = [u.index for u in self.utterances if u.failure]
        return {i for f in failed for i in (f - 1, f) if i >= 0}


__all__ = ["ReplayedUtterance", "SessionReplay", "TsneMap"]
