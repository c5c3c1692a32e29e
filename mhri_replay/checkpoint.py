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
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from .constants import ROBOT_ID
from .errors import MhriError, ModelError
from .features import HFFrozenVideo, TextEncoder, text_encoder, video_encoder
from .inputs import FrameConfig, slot_ids
from .log_format import SessionInfo
from .model import ModelConfig, WhomToRespond
from .priors import Priors
from .vocabulary import class_name, response_classes

FORMAT = "mhri-replay-model"
FORMAT_VERSION = 1
REQUIRED = ("format", "version", "model", "model_args", "frames", "text_encoder",
            "video_encoder", "max_humans", "priors")
# Files written before ModelConfig held its FrameConfig repeat the frame sampling in
# model_args; ``frames`` says the same.
_FRAME_ARGS = ("frames_per_camera", "frame_height", "frame_width", "head_crop")


def default_model_path() -> Path:
    return Path(__file__).resolve().parent / "models" / "default.pt"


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
        return "cnn" if self.video is None else self.video.spec

    def class_names(self, ids: list[str]) -> list[str]:
        return [class_name(c, ids) for c in self.classes]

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


def save_checkpoint(path: str | Path, lm: LoadedModel, train_config: dict[str, Any]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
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
    tmp = path.with_suffix(".tmp")
    torch.save(ckpt, tmp)
    tmp.replace(path)
    return path


def read_checkpoint(path: Path) -> dict[str, Any]:
    where = str(path)
    if not path.is_file():
        raise ModelError("no such model file", where, "give a .pt written by mhri-replay train")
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


def load_checkpoint(path: str | Path | None = None) -> LoadedModel:
    """A model ready to predict (eval mode); None means the shipped default model."""
    path = default_model_path() if path is None else Path(path)
    ckpt = read_checkpoint(path)
    where = str(path)
    try:
        frames = FrameConfig(**ckpt["frames"])
        args = {k: v for k, v in ckpt["model_args"].items() if k not in _FRAME_ARGS}
        cfg = ModelConfig(**args, frames=frames)
        model = WhomToRespond(cfg)
        model.load_state_dict(ckpt["model"])
    except (TypeError, ValueError, RuntimeError, KeyError, MhriError) as e:
        raise ModelError(f"the weights do not fit the model it describes ({e})", where,
                         "the file is damaged or from another version; retrain it") from None
    max_humans = int(ckpt["max_humans"])
    classes = response_classes(max_humans)
    stored = [tuple(c) for c in ckpt.get("response_classes", [list(c) for c in classes])]
    if stored != classes or cfg.n_responses != len(classes):
        raise ModelError("the checkpoint's response classes do not match its human count", where,
                         "the file is damaged; retrain it")
    model.eval()
    video = video_encoder(ckpt["video_encoder"], frames.frames_per_camera)
    return LoadedModel(path.stem, model, text_encoder(ckpt["text_encoder"]), video, max_humans,
                       Priors.from_dict(ckpt["priors"]), path, ckpt.get("metrics", {}),
                       ckpt.get("corpus", {}), ckpt.get("reference"))
