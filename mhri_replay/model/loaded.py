"""The record of a model in use (``LoadedModel``) and the checks a model file's declared
configuration goes through, shared by the torch checkpoint (``model.checkpoint``) and
the weights-only file (``model.weights``), which both import it.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mhri_replay.core.constants import ROBOT_ID, TSNE_MAPS
from mhri_replay.core.errors import MhriError, ModelError, printable
from mhri_replay.core.limits import (
    MAX_MODEL_LAYERS,
    MAX_MODEL_WIDTH,
    MAX_POSITIONS,
    MAX_REFERENCE_POINTS,
    MAX_TEXT_DIM,
    MAX_VIDEO_TOKENS,
    finite_in,
)
from mhri_replay.core.vocabulary import MAX_HUMANS, N_SLOTS, class_name, response_classes
from mhri_replay.inputs.encoders import HFFrozenVideo, TextEncoder, text_encoder, video_encoder
from mhri_replay.inputs.session import FrameConfig, slot_ids
from mhri_replay.logs.format import SessionInfo
from mhri_replay.model.config import UNSTATED, ModelConfig
from mhri_replay.model.priors import Priors

if TYPE_CHECKING:
    import torch

    from mhri_replay.model.network import WhomToRespond
    from mhri_replay.model.streaming import Folded


# Files written before ModelConfig held its FrameConfig repeat the frame sampling in
# model_args; ``frames`` says the same.
_FRAME_ARGS = ("frames_per_camera", "frame_height", "frame_width", "head_crop")


@dataclass
class LoadedModel:
    """A model in use: the network, the encoders that make its inputs, its label space
    and what it was trained on. ``load_checkpoint`` gives one, and so does training
    (``train.fit``), which ``save_checkpoint`` writes. A weights-only file gives one
    without the network (``model`` None) and with its folded step (``weights``)."""

    name: str
    model: WhomToRespond | None  # in eval mode; None: read from a weights-only file
    text: TextEncoder
    video: HFFrozenVideo | None  # None: the model's own SmallCNN on frames
    max_humans: int
    priors: Priors
    path: Path | None = None  # the file it was loaded from
    metrics: dict[str, Any] = field(default_factory=dict)  # training and CV figures
    corpus: dict[str, Any] = field(default_factory=dict)  # fingerprint and size of its corpus
    reference: dict[str, torch.Tensor | np.ndarray] | None = None  # the t-SNE reference map
    weights: Folded | None = None  # the folded step of a weights-only file
    model_config: ModelConfig | None = None  # its configuration (else the network's)

    @property
    def config(self) -> ModelConfig:
        return self.model.cfg if self.model is not None else self.model_config

    @property
    def folded(self) -> Folded:
        """The streaming step's constants: folded now from the network where there is one
        (a network can change in training, so it is folded again for each session), else
        as read from a weights-only file."""
        if self.model is None:
            return self.weights
        from mhri_replay.model.streaming import Folded

        return Folded(self.model)

    @property
    def frames(self) -> FrameConfig:
        return self.config.frames

    @property
    def classes(self) -> list[tuple[int, ...]]:
        return response_classes(self.max_humans)

    @property
    def video_spec(self) -> str:
        if self.video is not None:
            return self.video.spec
        return "none" if self.config.video == "none" else "cnn"

    def class_names(self, ids: list[str]) -> list[str]:
        """The name of each response class in a session whose slots are ``ids``. A session
        with fewer humans than the model cannot have some classes (they are masked out);
        they keep a placeholder name of their slots."""
        padded = [*ids, *(f"(slot {s})" for s in range(len(ids), N_SLOTS))]
        return [class_name(c, padded) for c in self.classes]

    def check_fits(self, info: SessionInfo, where: str) -> None:
        """Refuse a log whose participants fall outside the model's label space."""
        n = len(info.humans)
        if n > self.max_humans:
            ids = [ROBOT_ID, *"ABCD"[: self.max_humans]]
            raise ModelError(
                f"the log has {n} humans but model '{self.name}' was trained on sessions with "
                f"at most {self.max_humans} (response classes: "
                f"{', '.join(self.class_names(ids))})",
                where,
                f"train a model on logs with {n} humans: mhri-replay train CORPUS --out model.pt",
            )
        if n == 0:
            raise ModelError(
                "the log has no human participants; there is no one to respond to",
                where,
                "check the session metadata's participants",
            )
        slot_ids(info)


# Integer sizes of model_args and their bounds (checked before anything is built).
_SIZES = {
    "d_model": (1, MAX_MODEL_WIDTH),
    "n_head": (1, MAX_MODEL_LAYERS),
    "n_layer": (1, MAX_MODEL_LAYERS),
    "n_queries": (1, MAX_MODEL_LAYERS),
    "n_positions": (1, MAX_POSITIONS),
    "text_dim": (1, MAX_TEXT_DIM),
    "video_dim": (1, MAX_MODEL_WIDTH),
    "video_tokens": (0, MAX_VIDEO_TOKENS),
    "response_state": (1, MAX_MODEL_WIDTH),
    "n_responses": (2, 2**MAX_HUMANS),
}


def _bad(what: str, where: str) -> ModelError:
    return ModelError(what, where, "the file is damaged or not from mhri-replay train; retrain it")


def _whole(value: Any, lo: int, hi: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi


def check_args(ckpt: dict[str, Any], where: str) -> None:
    """The declared sizes and types of a checkpoint or a weights-only file, other than its
    arrays: a file of a few MB may not ask for gigabytes (docs/model.md, 'Limits')."""
    for key, kind in (
        ("model_args", dict),
        ("frames", dict),
        ("priors", dict),
        ("text_encoder", str),
        ("video_encoder", str),
    ):
        if not isinstance(ckpt[key], kind):
            raise _bad(f"'{key}' is a {type(ckpt[key]).__name__}, not a {kind.__name__}", where)
    if not _whole(ckpt["max_humans"], 1, MAX_HUMANS):
        raise _bad(
            f"max_humans {printable(ckpt['max_humans'], 40)} is not a whole number in "
            f"1..{MAX_HUMANS}",
            where,
        )
    args = ckpt["model_args"]
    for key, (lo, hi) in _SIZES.items():
        if key in args and not _whole(args[key], lo, hi):
            raise _bad(
                f"model_args {key}={printable(args[key], 40)} is out of range ({lo}..{hi})", where
            )
    if not finite_in(args.get("dropout", 0.0), 0.0, 1.0):
        raise _bad(
            f"model_args dropout={printable(args.get('dropout'), 40)} is out of range", where
        )
    for name in ("speaker_transition", "response"):
        t = ckpt["priors"].get(name)
        a = np.asarray(t) if _is_array(t) else None
        if a is None or a.dtype.kind != "f" or not np.isfinite(a).all() or (a < 0).any():
            raise _bad(f"priors '{name}' is missing or not a tensor of counts", where)
    ref = ckpt.get("reference")
    if ref is not None:
        _check_reference(ref, args.get("d_model"), where)


def model_config(ckpt: dict[str, Any], where: str) -> ModelConfig:
    """The configuration a checkpoint or a weights-only file declares (checked first)."""
    try:
        frames = FrameConfig(**ckpt["frames"])
        args = {k: v for k, v in ckpt["model_args"].items() if k not in _FRAME_ARGS}
        return ModelConfig(**{**UNSTATED, **args}, frames=frames)
    except (TypeError, ValueError, KeyError, MhriError) as e:
        raise ModelError(
            f"the model it describes is not valid ({e})",
            where,
            "the file is damaged or from another version; retrain it",
        ) from None


def model_parts(
    ckpt: dict[str, Any], cfg: ModelConfig, where: str
) -> tuple[Priors, TextEncoder, HFFrozenVideo | None]:
    """The label space, priors and encoders of a checkpoint or a weights-only file,
    checked against its configuration."""
    classes = response_classes(ckpt["max_humans"])
    stored = ckpt.get("response_classes", [list(c) for c in classes])
    try:
        stored = [tuple(c) for c in stored]
    except TypeError:
        stored = None
    if stored != classes or cfg.n_responses != len(classes):
        raise ModelError(
            "the checkpoint's response classes do not match its human count",
            where,
            "the file is damaged; retrain it",
        )
    priors = Priors.from_dict(ckpt["priors"])
    if tuple(priors.speaker_transition.shape) != (N_SLOTS + 1, N_SLOTS) or tuple(
        priors.response.shape
    ) != (2, 2, len(classes)):
        raise _bad(
            f"priors of shapes {tuple(priors.speaker_transition.shape)} and "
            f"{tuple(priors.response.shape)} do not fit {N_SLOTS} slots and "
            f"{len(classes)} response classes",
            where,
        )
    try:
        text = text_encoder(ckpt["text_encoder"])
        video = video_encoder(ckpt["video_encoder"], cfg.frames.frames_per_camera)
    except MhriError as e:
        raise ModelError(
            f"its encoder cannot be used: {e.what}", where, e.hint or "retrain it"
        ) from None
    if getattr(text, "dim", cfg.text_dim) != cfg.text_dim:
        raise _bad(
            f"text encoder '{text.spec}' gives {text.dim} values, the model reads {cfg.text_dim}",
            where,
        )
    return priors, text, video


_REFERENCE_KEYS = tuple(f"{m}_{k}" for m in TSNE_MAPS for k in ("features", "embedding", "labels"))


def _is_array(t: Any) -> bool:
    torch = sys.modules.get("torch")  # a tensor can only come from a loaded torch
    return isinstance(t, np.ndarray) or (torch is not None and isinstance(t, torch.Tensor))


def _check_reference(ref: Any, d_model: int | None, where: str) -> None:
    missing = [k for k in _REFERENCE_KEYS if not isinstance(ref, dict) or not _is_array(ref.get(k))]
    if missing:
        raise _bad(f"the t-SNE reference map lacks {', '.join(missing)}", where)
    for m in TSNE_MAPS:
        feats, emb, labels = (
            np.asarray(ref[f"{m}_{k}"]) for k in ("features", "embedding", "labels")
        )
        n = feats.shape[0] if feats.ndim == 2 else -1
        ok = (
            0 < n <= MAX_REFERENCE_POINTS
            and feats.shape[1] == d_model
            and tuple(emb.shape) == (n, 2)
            and tuple(labels.shape) == (n,)
            and labels.dtype.kind in "iu"
            and feats.dtype.kind == "f"
            and emb.dtype.kind == "f"
            and bool(np.isfinite(feats).all())
            and bool(np.isfinite(emb).all())
        )
        if not ok:
            raise _bad(
                f"the t-SNE reference map '{m}' has inconsistent shapes or values "
                f"(features {tuple(feats.shape)}, embedding {tuple(emb.shape)}, labels "
                f"{tuple(labels.shape)}; at most {MAX_REFERENCE_POINTS} points of "
                f"{d_model} values)",
                where,
            )
