"""Model files: a plain dict of tensors and plain values, loaded with weights_only.

A checkpoint holds everything needed to rebuild and run the model without the
training code: weights (``model``), the architecture (``model_args``), the frame
sampling (``frames``), the encoders' specs, the label vocabularies (slots and
response classes), the priors, the training corpus fingerprint, the training and
cross-validation metrics and the t-SNE ``reference`` map. Model files are untrusted
input: ``torch.load(..., weights_only=True)`` refuses anything that would run code.

A ``.safetensors`` model file (``model.weights``) holds the same model folded for
streaming, with no torch needed to read it: ``load_checkpoint`` reads either, and
imports torch only for a ``.pt``.
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mhri_replay.core.errors import MhriError, ModelError, printable
from mhri_replay.core.files import open_input
from mhri_replay.core.limits import (
    MAX_CHECKPOINT_BYTES,
    MAX_MODEL_PARAMETERS,
)
from mhri_replay.core.outputs import atomic_path
from mhri_replay.model.config import ModelConfig
from mhri_replay.model.loaded import (
    LoadedModel,
    _bad,
    check_args,
    model_config,
    model_parts,
)

if TYPE_CHECKING:
    from mhri_replay.model.network import WhomToRespond

WEIGHTS_SUFFIX = ".safetensors"  # a weights-only model file (model.weights)
FORMAT = "mhri-replay-model"
FORMAT_VERSION = 1
REQUIRED = (
    "format",
    "version",
    "model",
    "model_args",
    "frames",
    "text_encoder",
    "video_encoder",
    "max_humans",
    "priors",
)


MODELS_DIR = Path(__file__).resolve().parents[1] / "models"  # the models in the package
DEFAULT_MODEL = "default"
MODEL_SUFFIXES = (".pt", WEIGHTS_SUFFIX)


def default_model_path() -> Path:
    """The shipped model's torch checkpoint (training from it, ``train --init``)."""
    return MODELS_DIR / f"{DEFAULT_MODEL}.pt"


def bundled_models() -> list[str]:
    """The names of the models shipped in the package (``--model NAME``)."""
    return sorted({p.stem for p in MODELS_DIR.iterdir() if p.suffix in MODEL_SUFFIXES})


def model_file(spec: str | Path | None, torch_checkpoint: bool = False) -> Path:
    """The model file ``--model`` names: None is the default model; a bare name
    (``default``: no folder separator, no .pt or .safetensors suffix) is a bundled model
    only, never a file of that name in the working folder (which anyone may have put
    there): its weights-only file, which loads without torch, unless
    ``torch_checkpoint`` (training from it) asks for the .pt. A path (a separator or a
    model suffix: ``./default``, ``model.pt``) is itself, and its reader says what is
    wrong with it; a bare ``NAME.pt`` that is no file is the bundled one."""
    text = DEFAULT_MODEL if spec is None else str(spec)
    path = Path(text)
    looks_like_path = "/" in text or os.sep in text or path.suffix in MODEL_SUFFIXES
    if looks_like_path and (path.exists() or text != path.name):
        return path
    stem = path.stem if path.suffix in MODEL_SUFFIXES else path.name
    order = (
        (path.suffix,)
        if path.suffix in MODEL_SUFFIXES
        else (".pt",)
        if torch_checkpoint
        else (WEIGHTS_SUFFIX, ".pt")
    )
    for suffix in order:
        if (MODELS_DIR / f"{stem}{suffix}").is_file():
            return MODELS_DIR / f"{stem}{suffix}"
    raise ModelError(
        "no such model file, nor a bundled model of that name",
        printable(text, 200),
        "give a path (./NAME for a file in this folder, or a .pt written by "
        "mhri-replay train), or a bundled model: " + ", ".join(bundled_models()),
    )


def default_weights_path() -> Path:
    """The shipped model folded for streaming (``model.weights``): what a replay loads."""
    return default_model_path().with_suffix(".safetensors")


def save_checkpoint(
    path: str | Path,
    loaded: LoadedModel,
    train_config: dict[str, Any],
    inputs: Iterable[str | Path] = (),
) -> Path:
    """Write the model file through ``mhri_replay.core.outputs`` (never onto ``inputs``)."""
    import torch

    path = Path(path)
    model_args = asdict(loaded.config)
    del model_args["frames"]  # stored as "frames"
    ckpt = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "model": {k: v.detach().clone() for k, v in loaded.model.state_dict().items()},
        "model_args": model_args,
        "frames": asdict(loaded.frames),
        "text_encoder": loaded.text.spec,
        "video_encoder": loaded.video_spec,
        "max_humans": loaded.max_humans,
        "priors": loaded.priors.to_dict(),
        "response_classes": [list(c) for c in loaded.classes],
        "corpus": loaded.corpus,
        "metrics": loaded.metrics,
        "train_config": train_config,
    }
    if loaded.reference is not None:
        ckpt["reference"] = loaded.reference
    with atomic_path(path, inputs, "--out") as tmp:
        torch.save(ckpt, tmp)
    return path


def read_checkpoint(path: Path) -> dict[str, Any]:
    import torch

    where = str(path)
    if not path.exists():
        raise ModelError("no such model file", where, "give a .pt written by mhri-replay train")
    try:  # a regular file, sized first (core.files), read from the descriptor checked
        with open_input(path, "model file", MAX_CHECKPOINT_BYTES, ModelError) as f:
            ckpt = torch.load(io.BufferedReader(f), map_location="cpu", weights_only=True)
    except MhriError:
        raise
    except Exception as e:  # torch's loader on any bytes (IndexError, ...)
        raise ModelError(
            "is not a mhri-replay checkpoint or carries arbitrary Python objects; "
            "refusing to load it",
            where,
            f"only plain tensors and values are accepted ({type(e).__name__}); "
            "use a model written by mhri-replay train",
        ) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ModelError(
            "is not a mhri-replay checkpoint (no 'format' entry)",
            where,
            "use a model written by mhri-replay train",
        )
    missing = [k for k in REQUIRED if k not in ckpt]
    if missing:
        raise ModelError(
            f"the checkpoint lacks {', '.join(missing)}",
            where,
            "it is damaged or from another tool; retrain it",
        )
    if ckpt["version"] != FORMAT_VERSION:
        raise ModelError(
            f"checkpoint version {ckpt['version']} is not {FORMAT_VERSION}",
            where,
            "retrain the model with this version of mhri-replay",
        )
    return ckpt


MAX_STEP_ABS = 1e4  # as training's bound on weights (engine.train.MAX_WEIGHT_ABS)


def check_declared(ckpt: dict[str, Any], where: str) -> None:
    """Every size and type the checkpoint declares, checked before anything is built from
    it (``check_args``), and its weights."""
    import torch

    if not isinstance(ckpt["model"], dict):
        raise _bad(f"'model' is a {type(ckpt['model']).__name__}, not a dict", where)
    check_args(ckpt, where)
    for name, t in ckpt["model"].items():
        if not isinstance(t, torch.Tensor):
            raise _bad(f"weight '{printable(name, 80)}' is not a tensor", where)
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            raise ModelError(
                f"weight '{printable(name, 80)}' holds NaN or infinite values",
                where,
                "training diverged; retrain with a lower --lr",
            )
        if t.is_floating_point() and t.numel() and float(t.abs().max()) > MAX_STEP_ABS:
            raise _bad(
                f"weight '{printable(name, 80)}' holds values that are not finite or "
                f"over {MAX_STEP_ABS:g} (a trained model's are under 10)",
                where,
            )


def _build(cfg: ModelConfig, where: str) -> WhomToRespond:
    """The network, after counting its parameters on the meta device (no memory)."""
    import torch

    from mhri_replay.model.network import WhomToRespond

    with torch.device("meta"):
        n = sum(p.numel() for p in WhomToRespond(cfg).parameters())
    if n > MAX_MODEL_PARAMETERS:
        raise _bad(
            f"the model it describes has {n:,} parameters, over the limit of "
            f"{MAX_MODEL_PARAMETERS:,}",
            where,
        )
    return WhomToRespond(cfg)


def load_checkpoint(path: str | Path | None = None) -> LoadedModel:
    """A model ready to predict (eval mode); None means the shipped default model (its
    weights-only file: no torch). A ``.safetensors`` file is read by ``model.weights``."""
    path = model_file(path)
    if path.suffix == WEIGHTS_SUFFIX:
        from mhri_replay.model.weights import read_weights

        return read_weights(path)
    ckpt = read_checkpoint(path)
    where = str(path)
    check_declared(ckpt, where)
    cfg = model_config(ckpt, where)
    try:
        model = _build(cfg, where)
        model.load_state_dict(ckpt["model"])
    except ModelError:
        raise
    except (TypeError, ValueError, RuntimeError, KeyError, MhriError) as e:
        raise ModelError(
            f"the weights do not fit the model it describes ({e})",
            where,
            "the file is damaged or from another version; retrain it",
        ) from None
    priors, text, video = model_parts(ckpt, cfg, where)
    model.eval()
    loaded = LoadedModel(
        printable(path.stem, 80),
        model,
        text,
        video,
        ckpt["max_humans"],
        priors,
        path,
        ckpt.get("metrics", {}),
        ckpt.get("corpus", {}),
        ckpt.get("reference"),
    )
    import numpy as np

    from mhri_replay.model.weights import probe_step

    # Weights that are finite but overflow on the inputs a log may hold (3e38) would give
    # NaN probabilities and "none" everywhere, exit 0: one error here instead (folding
    # such weights overflows already: no warning lines, the error says it).
    with np.errstate(all="ignore"):
        folded = loaded.folded
    probe_step(folded, loaded.config, where)
    return loaded
