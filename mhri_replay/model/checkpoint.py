"""Model files: a plain dict of tensors and plain values, loaded with weights_only.

A checkpoint holds everything needed to rebuild and run the model without the
training code: weights (``model``), the architecture (``model_args``), the frame
sampling (``frames``), the encoders' specs, the label vocabularies (slots and
response classes), the priors, the training corpus fingerprint, the training and
cross-validation metrics and the t-SNE ``reference`` map. Model files are untrusted
input: ``torch.load(..., weights_only=True)`` refuses anything that would run code.
"""

from __future__ import annotations

import pickle
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from mhri_replay.core.constants import ROBOT_ID, TSNE_MAPS
from mhri_replay.core.errors import MhriError, ModelError, printable
from mhri_replay.core.limits import (
    MAX_CHECKPOINT_BYTES,
    MAX_MODEL_LAYERS,
    MAX_MODEL_PARAMETERS,
    MAX_MODEL_WIDTH,
    MAX_POSITIONS,
    MAX_REFERENCE_POINTS,
    MAX_TEXT_DIM,
    MAX_VIDEO_TOKENS,
    finite_in,
)
from mhri_replay.core.vocabulary import MAX_HUMANS, N_SLOTS, class_name, response_classes
from mhri_replay.inputs.session import FrameConfig, slot_ids
from mhri_replay.logs.format import SessionInfo
from mhri_replay.logs.outputs import atomic_path
from mhri_replay.model.features import HFFrozenVideo, TextEncoder, text_encoder, video_encoder
from mhri_replay.model.network import ModelConfig, WhomToRespond
from mhri_replay.model.priors import Priors

FORMAT = "mhri-replay-model"
FORMAT_VERSION = 1
REQUIRED = ("format", "version", "model", "model_args", "frames", "text_encoder",
            "video_encoder", "max_humans", "priors")
# Files written before ModelConfig held its FrameConfig repeat the frame sampling in
# model_args; ``frames`` says the same.
_FRAME_ARGS = ("frames_per_camera", "frame_height", "frame_width", "head_crop")


def default_model_path() -> Path:
    return Path(__file__).resolve().parents[1] / "models" / "default.pt"


@dataclass
class LoadedModel:
    """A model in use: the network, the encoders that make its inputs, its label space
    and what it was trained on. ``load_checkpoint`` gives one, and so does training
    (``train.fit``), which ``save_checkpoint`` writes."""

    name: str
    model: WhomToRespond  # in eval mode
    text: TextEncoder
    video: HFFrozenVideo | None  # None: the model's own SmallCNN on frames
    max_humans: int
    priors: Priors
    path: Path | None = None  # the file it was loaded from
    metrics: dict[str, Any] = field(default_factory=dict)  # training and CV figures
    corpus: dict[str, Any] = field(default_factory=dict)  # fingerprint and size of its corpus
    reference: dict[str, torch.Tensor] | None = None  # the t-SNE reference map

    @property
    def config(self) -> ModelConfig:
        return self.model.cfg

    @property
    def frames(self) -> FrameConfig:
        return self.model.cfg.frames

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
            ids = [ROBOT_ID, *"ABCD"[:self.max_humans]]
            raise ModelError(
                f"the log has {n} humans but model '{self.name}' was trained on sessions with "
                f"at most {self.max_humans} (response classes: "
                f"{', '.join(self.class_names(ids))})", where,
                f"train a model on logs with {n} humans: mhri-replay train CORPUS --out model.pt")
        if n == 0:
            raise ModelError("the log has no human participants; there is no one to respond to",
                             where, "check the session metadata's participants")
        slot_ids(info)


def save_checkpoint(path: str | Path, lm: LoadedModel, train_config: dict[str, Any],
                    inputs: Iterable[str | Path] = ()) -> Path:
    """Write the model file through ``mhri_replay.logs.outputs`` (never onto ``inputs``)."""
    path = Path(path)
    model_args = asdict(lm.config)
    del model_args["frames"]  # stored as "frames"
    ckpt = {
        "format": FORMAT, "version": FORMAT_VERSION,
        "model": {k: v.detach().clone() for k, v in lm.model.state_dict().items()},
        "model_args": model_args, "frames": asdict(lm.frames),
        "text_encoder": lm.text.spec, "video_encoder": lm.video_spec,
        "max_humans": lm.max_humans, "priors": lm.priors.to_dict(),
        "response_classes": [list(c) for c in lm.classes],
        "corpus": lm.corpus, "metrics": lm.metrics, "train_config": train_config,
    }
    if lm.reference is not None:
        ckpt["reference"] = lm.reference
    with atomic_path(path, inputs, "--out") as tmp:
        torch.save(ckpt, tmp)
    return path


def read_checkpoint(path: Path) -> dict[str, Any]:
    where = str(path)
    if not path.is_file():
        raise ModelError("no such model file", where, "give a .pt written by mhri-replay train")
    if path.stat().st_size > MAX_CHECKPOINT_BYTES:
        raise ModelError(f"the file is {path.stat().st_size:,} bytes, over the "
                         f"{MAX_CHECKPOINT_BYTES:,} byte limit of a checkpoint", where,
                         "use a model written by mhri-replay train")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, AttributeError,
            ImportError, TypeError) as e:
        raise ModelError("is not a mhri-replay checkpoint or carries arbitrary Python objects; "
                         "refusing to load it", where,
                         f"only plain tensors and values are accepted ({type(e).__name__}); "
                         "use a model written by mhri-replay train") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ModelError("is not a mhri-replay checkpoint (no 'format' entry)", where,
                         "use a model written by mhri-replay train")
    missing = [k for k in REQUIRED if k not in ckpt]
    if missing:
        raise ModelError(f"the checkpoint lacks {', '.join(missing)}", where,
                         "it is damaged or from another tool; retrain it")
    if ckpt["version"] != FORMAT_VERSION:
        raise ModelError(f"checkpoint version {ckpt['version']} is not {FORMAT_VERSION}", where,
                         "retrain the model with this version of mhri-replay")
    return ckpt


# Integer sizes of model_args and their bounds (checked before anything is built).
_SIZES = {
    "d_model": (1, MAX_MODEL_WIDTH), "n_head": (1, MAX_MODEL_LAYERS),
    "n_layer": (1, MAX_MODEL_LAYERS), "n_queries": (1, MAX_MODEL_LAYERS),
    "n_positions": (1, MAX_POSITIONS), "text_dim": (1, MAX_TEXT_DIM),
    "video_dim": (1, MAX_MODEL_WIDTH), "video_tokens": (0, MAX_VIDEO_TOKENS),
    "response_state": (1, MAX_MODEL_WIDTH), "n_responses": (2, 2 ** MAX_HUMANS),
}
_REFERENCE_KEYS = tuple(f"{m}_{k}" for m in TSNE_MAPS for k in ("features", "embedding", "labels"))


def _bad(what: str, where: str) -> ModelError:
    return ModelError(what, where, "the file is damaged or not from mhri-replay train; retrain it")


def _whole(value: Any, lo: int, hi: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi


def check_declared(ckpt: dict[str, Any], where: str) -> None:
    """Every size and type the checkpoint declares, checked before anything is built from
    it: a file of a few MB may not ask for gigabytes (docs/model.md, 'Limits')."""
    for key, kind in (("model", dict), ("model_args", dict), ("frames", dict),
                      ("priors", dict), ("text_encoder", str), ("video_encoder", str)):
        if not isinstance(ckpt[key], kind):
            raise _bad(f"'{key}' is a {type(ckpt[key]).__name__}, not a {kind.__name__}", where)
    if not _whole(ckpt["max_humans"], 1, MAX_HUMANS):
        raise _bad(f"max_humans {printable(ckpt['max_humans'], 40)} is not a whole number in "
                   f"1..{MAX_HUMANS}", where)
    args = ckpt["model_args"]
    for key, (lo, hi) in _SIZES.items():
        if key in args and not _whole(args[key], lo, hi):
            raise _bad(f"model_args {key}={printable(args[key], 40)} is out of range "
                       f"({lo}..{hi})", where)
    if not finite_in(args.get("dropout", 0.0), 0.0, 1.0):
        raise _bad(f"model_args dropout={printable(args.get('dropout'), 40)} is out of range",
                   where)
    for name, t in ckpt["model"].items():
        if not isinstance(t, torch.Tensor):
            raise _bad(f"weight '{printable(name, 80)}' is not a tensor", where)
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise ModelError(f"weight '{printable(name, 80)}' holds NaN or infinite values",
                             where, "training diverged; retrain with a lower --lr")
    for name in ("speaker_transition", "response"):
        t = ckpt["priors"].get(name)
        if not isinstance(t, torch.Tensor) or not t.is_floating_point() \
                or not bool(torch.isfinite(t).all()) or bool((t < 0).any()):
            raise _bad(f"priors '{name}' is missing or not a tensor of counts", where)
    ref = ckpt.get("reference")
    if ref is not None:
        _check_reference(ref, args.get("d_model"), where)


def _check_reference(ref: Any, d_model: int | None, where: str) -> None:
    missing = [k for k in _REFERENCE_KEYS if not isinstance(ref, dict)
               or not isinstance(ref.get(k), torch.Tensor)]
    if missing:
        raise _bad(f"the t-SNE reference map lacks {', '.join(missing)}", where)
    for m in TSNE_MAPS:
        feats, emb, labels = (ref[f"{m}_{k}"] for k in ("features", "embedding", "labels"))
        n = feats.shape[0] if feats.dim() == 2 else -1
        ok = (0 < n <= MAX_REFERENCE_POINTS and feats.shape[1] == d_model
              and tuple(emb.shape) == (n, 2) and tuple(labels.shape) == (n,)
              and not labels.is_floating_point()
              and bool(torch.isfinite(feats).all()) and bool(torch.isfinite(emb).all()))
        if not ok:
            raise _bad(f"the t-SNE reference map '{m}' has inconsistent shapes or values "
                       f"(features {tuple(feats.shape)}, embedding {tuple(emb.shape)}, labels "
                       f"{tuple(labels.shape)}; at most {MAX_REFERENCE_POINTS} points of "
                       f"{d_model} values)", where)


def _build(cfg: ModelConfig, where: str) -> WhomToRespond:
    """The network, after counting its parameters on the meta device (no memory)."""
    with torch.device("meta"):
        n = sum(p.numel() for p in WhomToRespond(cfg).parameters())
    if n > MAX_MODEL_PARAMETERS:
        raise _bad(f"the model it describes has {n:,} parameters, over the limit of "
                   f"{MAX_MODEL_PARAMETERS:,}", where)
    return WhomToRespond(cfg)


def load_checkpoint(path: str | Path | None = None) -> LoadedModel:
    """A model ready to predict (eval mode); None means the shipped default model."""
    path = default_model_path() if path is None else Path(path)
    ckpt = read_checkpoint(path)
    where = str(path)
    check_declared(ckpt, where)
    try:
        frames = FrameConfig(**ckpt["frames"])
        args = {k: v for k, v in ckpt["model_args"].items() if k not in _FRAME_ARGS}
        cfg = ModelConfig(**args, frames=frames)
        model = _build(cfg, where)
        model.load_state_dict(ckpt["model"])
    except ModelError:
        raise
    except (TypeError, ValueError, RuntimeError, KeyError, MhriError) as e:
        raise ModelError(f"the weights do not fit the model it describes ({e})", where,
                         "the file is damaged or from another version; retrain it") from None
    max_humans = ckpt["max_humans"]
    classes = response_classes(max_humans)
    stored = ckpt.get("response_classes", [list(c) for c in classes])
    try:
        stored = [tuple(c) for c in stored]
    except TypeError:
        stored = None
    if stored != classes or cfg.n_responses != len(classes):
        raise ModelError("the checkpoint's response classes do not match its human count", where,
                         "the file is damaged; retrain it")
    priors = Priors.from_dict(ckpt["priors"])
    if tuple(priors.speaker_transition.shape) != (N_SLOTS + 1, N_SLOTS) \
            or tuple(priors.response.shape) != (2, 2, len(classes)):
        raise _bad(f"priors of shapes {tuple(priors.speaker_transition.shape)} and "
                   f"{tuple(priors.response.shape)} do not fit {N_SLOTS} slots and "
                   f"{len(classes)} response classes", where)
    model.eval()
    try:
        text = text_encoder(ckpt["text_encoder"])
        video = video_encoder(ckpt["video_encoder"], frames.frames_per_camera)
    except MhriError as e:
        raise ModelError(f"its encoder cannot be used: {e.what}", where,
                         e.hint or "retrain it") from None
    if getattr(text, "dim", cfg.text_dim) != cfg.text_dim:
        raise _bad(f"text encoder '{text.spec}' gives {text.dim} values, the model reads "
                   f"{cfg.text_dim}", where)
    return LoadedModel(path.stem, model, text, video, max_humans, priors, path,
                       ckpt.get("metrics", {}), ckpt.get("corpus", {}), ckpt.get("reference"))
