"""Weights-only model files: the folded streaming step, read without torch.

A replay runs the model's folded step (``streaming.StreamingStep``), which is numpy;
reading a torch checkpoint to fold it costs the import of torch, seconds on a loaded
machine. ``export_weights`` writes a model as a safetensors file instead: the step's
folded constants (the fields ``streaming.Folded.FIELDS`` lists, those the model's
parts have), the priors and the t-SNE reference map as arrays, and the rest of the
checkpoint (configuration, encoders, label space, corpus, metrics) as JSON in the
file's metadata, with the structure of the folded constants (numbers, tuples, lists,
norms) beside it. A field renamed is a new ``FORMAT_VERSION``, and the files of the
older versions are read with its old name (``RENAMED``). ``read_weights`` gives a
``LoadedModel`` without a network that predicts as the checkpoint does
(tests/model/test_weights.py).

The file is untrusted input: safetensors reads no code and checks its own header;
here the file size, every declared size and type (``checkpoint.check_args``), the
arrays' types and values, the structure's depth and names are checked, and the
step is run once on empty inputs before the model is handed out, so that arrays of
the wrong shapes are one clear error and not a failure in the middle of a replay.

    mhri-replay fold model.pt --out model.safetensors
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from mhri_replay.core.cache import file_sha256 as _sha256
from mhri_replay.core.errors import ModelError, printable
from mhri_replay.core.files import json_depth, read_input
from mhri_replay.core.limits import MAX_CHECKPOINT_BYTES
from mhri_replay.core.outputs import atomic_path
from mhri_replay.core.vocabulary import MAX_HUMANS, N_SLOTS
from mhri_replay.inputs import contract as C
from mhri_replay.inputs.session import N_CUES, N_PERSON_FEATURES
from mhri_replay.model.loaded import (
    LoadedModel,
    _bad,
    check_args,
    model_config,
    model_parts,
)
from mhri_replay.model.streaming import Folded, StreamingStep, _Norm

FORMAT = "mhri-replay-weights"
FORMAT_VERSION = 2  # 2: the head-crop encoder's constants named for the crops (RENAMED)
# The fields of the folded step whose names changed, by the version that renamed them:
# a file of an older version is read with them renamed (``Folded.FIELDS``).
RENAMED = {
    2: {
        "face_encoder": "people_encoder",
        "empty_faces": "empty_people",
        "w_face1": "w_crop1",
        "b_face1": "b_crop1",
        "w_face2": "w_crop2",
        "b_face2": "b_crop2",
        "half": "crop_half",
        "quarter": "crop_quarter",
        "w_face": "w_crop",
        "b_face": "b_crop",
    }
}
META_KEY = "mhri_replay"
# What the metadata carries from a checkpoint, beside the arrays.
_PLAIN = (
    "model_args",
    "frames",
    "text_encoder",
    "video_encoder",
    "max_humans",
    "response_classes",
    "metrics",
    "corpus",
)
_DTYPES = ("float32", "bool", "int64")  # what a folded step, priors and a map hold
_MAX_DEPTH = 4  # the folded constants: a list of tuples of arrays at most, and a norm
_MAX_NODES = 10_000


def file_sha256(path: Path) -> str:
    """The SHA-256 of a model file (``core.cache.file_sha256`` with a model file's bound)."""
    return _sha256(path, "model file", MAX_CHECKPOINT_BYTES, ModelError)


# -- a tree of arrays and numbers <-> flat arrays and a JSON structure ------------------
def _flatten(value: Any, name: str, arrays: dict[str, np.ndarray]) -> Any:
    """The JSON structure of ``value``; its arrays go into ``arrays`` under dotted names."""
    if isinstance(value, np.ndarray):
        arrays[name] = np.ascontiguousarray(value)
        return {"array": name}
    if isinstance(value, _Norm):
        return {
            "norm": [
                _flatten(value.g, f"{name}.g", arrays),
                _flatten(value.b, f"{name}.b", arrays),
                float(value.eps),
            ]
        }
    if isinstance(value, bool | int | float):
        return value
    if isinstance(value, list | tuple):
        kind = "list" if isinstance(value, list) else "tuple"
        return {kind: [_flatten(v, f"{name}.{i}", arrays) for i, v in enumerate(value)]}
    if isinstance(value, dict):
        return {"dict": {k: _flatten(v, f"{name}.{k}", arrays) for k, v in value.items()}}
    raise TypeError(
        f"'{name}' is a {type(value).__name__}: only arrays, numbers, tuples, "
        "lists, dicts and norms can be written"
    )


class _Reader:
    """Builds the tree back from its structure, checking each node; counts the nodes."""

    def __init__(self, arrays: dict[str, np.ndarray], where: str):
        self.arrays, self.where, self.nodes, self.used = arrays, where, 0, set()

    def __call__(self, spec: Any, depth: int = 0) -> Any:
        self.nodes += 1
        if depth > _MAX_DEPTH or self.nodes > _MAX_NODES:
            raise _bad(
                f"the folded step is nested deeper than {_MAX_DEPTH} or has over "
                f"{_MAX_NODES} parts",
                self.where,
            )
        if isinstance(spec, bool | int):
            return spec
        if isinstance(spec, float):
            if not math.isfinite(spec):
                raise _bad(f"the folded step holds the number {spec}", self.where)
            return spec
        if isinstance(spec, dict) and len(spec) == 1:
            ((kind, body),) = spec.items()
            if kind == "array" and isinstance(body, str) and body in self.arrays:
                self.used.add(body)
                return self.arrays[body]
            if kind in ("list", "tuple") and isinstance(body, list):
                items = [self(v, depth + 1) for v in body]
                return items if kind == "list" else tuple(items)
            if kind == "dict" and isinstance(body, dict):
                return {str(k): self(v, depth + 1) for k, v in body.items()}
            if kind == "norm" and isinstance(body, list) and len(body) == 3:
                g, b, eps = (self(v, depth + 1) for v in body)
                if (
                    isinstance(g, np.ndarray)
                    and isinstance(b, np.ndarray)
                    and isinstance(eps, float)
                    and eps > 0
                ):
                    return _Norm(g, b, eps)
        raise _bad(
            f"the folded step's structure has an entry it cannot read "
            f"({printable(json.dumps(spec)[:80], 80)})",
            self.where,
        )


# -- writing --------------------------------------------------------------------------------
def export_weights(
    loaded: LoadedModel,
    path: str | Path,
    inputs: Iterable[str | Path] = (),
) -> Path:
    """Write ``loaded`` (a model with its network: a loaded checkpoint or a trained one) as a
    weights-only file through ``mhri_replay.core.outputs``."""
    path = Path(path)
    if loaded.model is None:
        raise ModelError(
            "the model has no network to fold (it was read from a weights-only file)",
            str(loaded.path),
            "give the .pt it was exported from",
        )
    from dataclasses import asdict

    arrays: dict[str, np.ndarray] = {}
    step = loaded.folded.fields()
    model_args = asdict(loaded.config)
    del model_args["frames"]
    meta = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "name": loaded.name,
        "model_args": model_args,
        "frames": asdict(loaded.frames),
        "text_encoder": loaded.text.spec,
        "video_encoder": loaded.video_spec,
        "max_humans": loaded.max_humans,
        "response_classes": [list(c) for c in loaded.classes],
        "metrics": loaded.metrics,
        "corpus": loaded.corpus,
        "source_sha256": (
            file_sha256(loaded.path) if loaded.path and loaded.path.is_file() else None
        ),
        "step": _flatten(step, "step", arrays),
        "priors": _flatten(
            {
                k: np.asarray(v, np.float32)
                for k, v in (
                    ("speaker_transition", loaded.priors.speaker_transition),
                    ("response", loaded.priors.response),
                )
            },
            "priors",
            arrays,
        ),
    }
    if loaded.reference is not None:
        meta["reference"] = _flatten(
            {k: np.asarray(v) for k, v in loaded.reference.items()}, "reference", arrays
        )
    from safetensors.numpy import save_file

    with atomic_path(path, inputs, "--out") as tmp:
        save_file(arrays, str(tmp), metadata={META_KEY: json.dumps(meta)})
    return path


# -- reading --------------------------------------------------------------------------------
MAX_STEP_ABS = 1e4  # as training's bound on weights (engine.train.MAX_WEIGHT_ABS)
_MAX_META_DEPTH = 32  # the metadata's JSON: a configuration, metrics, the folded structure


def _read_arrays(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The metadata and arrays of a weights-only file, from its bytes read once through
    ``core.files`` (safetensors never opens the path: a path swapped for a FIFO after the
    check cannot hang it)."""
    from safetensors import SafetensorError
    from safetensors.numpy import load

    where = str(path)
    if not path.exists():
        raise ModelError("no such model file", where, "give a .pt written by mhri-replay train")
    data = read_input(path, "model file", MAX_CHECKPOINT_BYTES, ModelError)
    n = int.from_bytes(data[:8], "little") if len(data) >= 8 else -1
    if not 2 <= n <= len(data) - 8:
        raise ModelError(
            "is not a safetensors file (its header length does not fit the file)",
            where,
            "use a file written by mhri-replay fold",
        )
    try:  # safetensors checks the header and every array's extent before anything is read
        arrays = load(data)
        header = json.loads(data[8 : 8 + n])
    except (SafetensorError, ValueError, RecursionError) as e:
        raise ModelError(
            f"is not a safetensors file ({printable(str(e), 120)})",
            where,
            "use a file written by mhri-replay fold",
        ) from None
    meta = (header.get("__metadata__") or {}).get(META_KEY) if isinstance(header, dict) else None
    if not isinstance(meta, str):
        raise _bad("the file has no mhri-replay metadata", where)
    bad = [k for k, a in arrays.items() if a.dtype.name not in _DTYPES]
    if bad:
        raise _bad(f"array '{printable(bad[0], 80)}' is not of type {', '.join(_DTYPES)}", where)
    if json_depth(meta) > _MAX_META_DEPTH:
        raise _bad(f"the file's metadata is nested deeper than {_MAX_META_DEPTH} levels", where)
    try:
        meta = json.loads(meta)
    except (ValueError, RecursionError):
        meta = None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise _bad("the file's metadata is not a mhri-replay weights description", where)
    version = meta.get("version")
    if not (
        isinstance(version, int)
        and 1 <= version <= FORMAT_VERSION
        and not isinstance(version, bool)
    ):
        raise ModelError(
            f"weights version {printable(version, 20)} is not 1..{FORMAT_VERSION}",
            where,
            "export it again with this version: mhri-replay fold MODEL.pt",
        )
    for name, a in arrays.items():
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise ModelError(
                f"array '{printable(name, 80)}' holds NaN or infinite values",
                where,
                "training diverged; retrain with a lower --lr",
            )
        if (
            name.startswith("step.")
            and a.dtype.kind == "f"
            and a.size
            and float(np.abs(a).max()) > MAX_STEP_ABS
        ):
            raise _bad(
                f"array '{printable(name, 80)}' holds values over {MAX_STEP_ABS:g} (a "
                "trained model's are under 10)",
                where,
            )
    return meta, arrays


# The extreme inputs a step may meet: face features are clipped to [-4, 4]
# (``inputs.face_features``), the others lie in [-1, 1] or [0, 1]; pixels in 0..255.
_PROBES = ((0.0, 0), (4.0, 255), (-4.0, 255))


def _probe(make_step: Callable[[], StreamingStep], where: str) -> None:
    """Steps on empty inputs and on the extreme inputs of the sizes the configuration
    declares (``_PROBES``): arrays that do not fit each other fail here, as one error,
    and so do weights that are finite but overflow (3e38) on an input a log may hold."""
    for fill, pixel in _PROBES:
        step = make_step()
        cfg = step.cfg
        fr = cfg.frames
        k, crop = fr.frames_per_camera, fr.head_crop
        unit = float(np.sign(fill))
        video = (
            np.full((2, k, fr.height, fr.width), pixel, np.uint8)
            if cfg.video == "cnn"
            else np.full((cfg.video_tokens, cfg.video_dim), unit, np.float32)
        )
        people = (
            np.full((MAX_HUMANS, N_PERSON_FEATURES), fill, np.float32)
            if cfg.people == "faces"
            else np.full((2, MAX_HUMANS, k, crop, crop), pixel, np.uint8)
        )
        x = {
            C.VIDEO: video,
            C.TEXT: np.full(cfg.text_dim, unit, np.float32),
            C.TIMING: np.full(4, abs(unit), np.float32),
            C.IS_ROBOT: np.asarray(False),
            C.FACES if cfg.people == "faces" else C.HEADS: people,
            C.KNOWN_SPEAKER: np.asarray(-1),
            C.CUES: np.full(N_CUES, abs(unit), np.float32),
            C.NAMED: np.full(MAX_HUMANS, abs(unit), np.float32),
            **{i.name: np.full(i.size, abs(unit), np.float32) for i in C.cue_inputs(cfg)},
        }
        with np.errstate(all="ignore"):
            out = step(x)
        want = {
            "speaker_logits": (N_SLOTS,),
            "listener_logits": (N_SLOTS,),
            "response_logits": (cfg.n_responses,),
            "scene_feature": (cfg.d_model,),
        }
        for key, shape in want.items():
            if np.shape(out[key]) != shape:
                raise _bad(
                    f"its step gives {key} of shape {np.shape(out[key])}, not {shape}", where
                )
            if not np.isfinite(out[key]).all():
                raise _bad(
                    f"its step gives {key} values that are not finite or overflow on "
                    f"inputs of {fill:g} (weights too large for the inputs a log "
                    "may hold)",
                    where,
                )


def probe_step(folded: Folded, cfg: Any, where: str) -> None:
    """``_probe`` of a folded step, its failures one ModelError (a weights-only file's, or
    a checkpoint's folded at load)."""
    slots = np.ones(N_SLOTS, bool)
    try:
        _probe(
            lambda: StreamingStep(folded, slots, np.ones(cfg.n_responses, bool), False, cfg), where
        )
    except ModelError:
        raise
    except (AttributeError, KeyError, TypeError, ValueError, IndexError) as e:
        raise ModelError(
            f"the folded step does not fit the model it describes ({printable(str(e), 120)})",
            where,
            "export it again: mhri-replay fold MODEL.pt",
        ) from None


def read_weights(path: str | Path) -> LoadedModel:
    """A model ready to predict, from a weights-only file; no torch."""
    path = Path(path)
    where = str(path)
    meta, arrays = _read_arrays(path)
    missing = [k for k in (*_PLAIN, "step", "priors") if k not in meta]
    if missing:
        raise _bad(f"the file lacks {', '.join(missing)}", where)
    read = _Reader(arrays, where)
    plain = {k: meta[k] for k in _PLAIN}
    plain["priors"] = read(meta["priors"])
    if not isinstance(plain["priors"], dict):
        raise _bad("'priors' is not a set of arrays", where)
    reference = read(meta["reference"]) if meta.get("reference") is not None else None
    if reference is not None:
        plain["reference"] = reference
    check_args(plain, where)
    cfg = model_config(plain, where)
    priors, text, video = model_parts(plain, cfg, where)
    step = read(meta["step"])
    unused = set(arrays) - read.used
    if unused:
        raise _bad(
            f"the file holds arrays it does not use ({printable(sorted(unused)[0], 80)})", where
        )
    if not isinstance(step, dict):
        raise _bad("the folded step is not a set of named fields", where)
    for v in range(meta["version"] + 1, FORMAT_VERSION + 1):  # an older file's names
        step = {RENAMED.get(v, {}).get(k, k): x for k, x in step.items()}
    unknown = set(step) - set(Folded.FIELDS)
    if unknown:
        raise _bad(
            f"the folded step holds a field '{printable(sorted(unknown)[0], 40)}' that "
            f"weights version {meta['version']} does not have",
            where,
        )
    # The session's key/value cache is sized by the declared layers, positions and width:
    # they must be those of the arrays the file holds before anything is allocated.
    wpe, blocks = step.get("wpe_b"), step.get("blocks")
    if not (
        isinstance(wpe, np.ndarray)
        and wpe.shape == (cfg.n_positions, cfg.d_model)
        and isinstance(blocks, list)
        and len(blocks) == cfg.n_layer
    ):
        raise _bad(
            f"the folded step does not hold the {cfg.n_layer} layers and "
            f"{cfg.n_positions} positions of width {cfg.d_model} it declares",
            where,
        )
    if step.get("wide", False) is not cfg.wide:  # absent from files folded before it
        raise _bad(
            f"the folded step {'lacks' if cfg.wide else 'has'} the wide path its "
            f"configuration says it {'has' if cfg.wide else 'lacks'}",
            where,
        )
    folded = Folded.of(step)
    probe_step(folded, cfg, where)
    return LoadedModel(
        printable(meta.get("name") or path.stem, 80),
        None,
        text,
        video,
        plain["max_humans"],
        priors,
        path,
        meta["metrics"] or {},
        meta["corpus"] or {},
        reference,
        folded,
        cfg,
    )
