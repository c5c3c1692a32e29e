"""Weights-only model files: the folded step read back without torch, as untrusted input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import SAMPLE_LOGS
from safetensors.numpy import load_file, save_file

from mhri_replay.cli import main
from mhri_replay.core.errors import ModelError
from mhri_replay.inputs.session import CAMERAS
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.checkpoint import default_model_path, default_weights_path, load_checkpoint
from mhri_replay.model.predict import StreamingPredictor, predict_log
from mhri_replay.model.streaming import Folded, _Norm
from mhri_replay.model.weights import META_KEY, export_weights, file_sha256, read_weights

LOG = SAMPLE_LOGS / "task_01.mcap"
# A fresh interpreter: the shipped model's decisions on the sample log, and whether torch
# was imported on the way.
TORCH_FREE = f"""
import json, sys
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.checkpoint import load_checkpoint
from mhri_replay.model.predict import predict_log
preds = list(predict_log(load_checkpoint(), SessionLog({str(LOG)!r})))
print(json.dumps({{"torch": "torch" in sys.modules,
                   "response": [p.response_probs for p in preds],
                   "speaker": [p.speaker_probs for p in preds]}}))
"""


@pytest.fixture(scope="module")
def checkpoint():
    return load_checkpoint(default_model_path())


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if isinstance(a, _Norm):
        return isinstance(b, _Norm) and _same((a.g, a.b, a.eps), (b.g, b.b, b.eps))
    if isinstance(a, list | tuple):
        return type(a) is type(b) and len(a) == len(b) and all(map(_same, a, b))
    return a == b


def test_the_shipped_weights_are_the_shipped_checkpoint_folded(checkpoint):
    """Every folded constant of the shipped .pt, whatever the step holds, is in the shipped
    .safetensors (re-export after retraining: mhri-replay fold, as its message says)."""
    shipped = read_weights(default_weights_path())
    hint = (
        "re-export it: mhri-replay fold mhri_replay/models/default.pt "
        "--out mhri_replay/models/default.safetensors"
    )
    with open(default_weights_path(), "rb") as f:
        n = int.from_bytes(f.read(8), "little")
        meta = json.loads(json.loads(f.read(n))["__metadata__"][META_KEY])
    assert meta["source_sha256"] == file_sha256(default_model_path()), hint
    fresh = vars(Folded(checkpoint.model))
    assert fresh.keys() == vars(shipped.weights).keys(), hint
    for k, v in fresh.items():
        assert _same(v, vars(shipped.weights)[k]), (k, hint)
    assert shipped.config == checkpoint.config and shipped.classes == checkpoint.classes
    for k, v in checkpoint.reference.items():
        assert np.array_equal(shipped.reference[k], v.numpy())


def test_the_torch_free_step_decides_as_the_torch_model():
    """The shipped weights, in a process that never imports torch, give the decisions of
    the torch network run over the whole session (forward), utterance by utterance."""
    out = subprocess.run(
        [sys.executable, "-c", TORCH_FREE], capture_output=True, text=True, check=True
    )
    free = json.loads(out.stdout)
    assert free["torch"] is False
    loaded = load_checkpoint(default_model_path())
    log = SessionLog(LOG)
    sp = StreamingPredictor(loaded, log.info, log.where)
    rows = [sp.inputs(w) for w in log.windows(CAMERAS)]
    x = {
        k: torch.stack([torch.from_numpy(np.asarray(r[k])) for r in rows])[None]
        for k in rows[0]
        if k != "video_absent"
    }  # (1, T, ...)
    x["video_absent"] = torch.tensor([bool(rows[0]["video_absent"])])
    with torch.inference_mode():  # the inputs the model reads, by name
        full = loaded.model(
            x, torch.from_numpy(sp.slot_mask)[None], torch.from_numpy(sp.class_mask)[None]
        )
    response = full["response_logits"][0].softmax(-1).numpy()  # (T, R)
    speaker = full["speaker_logits"][0].softmax(-1).numpy()  # (T, S)
    assert len(free["response"]) == len(rows) > 0
    for t, (r, s) in enumerate(zip(free["response"], free["speaker"], strict=True)):
        assert list(r.values()) == pytest.approx(response[t, sp.valid].tolist(), abs=1e-5)
        assert list(s.values()) == pytest.approx(speaker[t, : sp.n].tolist(), abs=1e-5)


def test_fold_command_round_trips(tmp_path, checkpoint):
    out = tmp_path / "m.safetensors"
    assert main(["fold", str(default_model_path()), "--out", str(out)]) == 0
    log = SessionLog(LOG)
    a = list(predict_log(load_checkpoint(out), log))
    b = list(predict_log(checkpoint, log))
    assert [p.response_probs for p in a] == [p.response_probs for p in b]
    assert main(["fold", str(out), "--out", str(tmp_path / "n.safetensors")]) == 2
    assert main(["fold", str(default_model_path()), "--out", str(tmp_path / "m.pt")]) == 2


# -- untrusted input ----------------------------------------------------------------------
def _rewrite(src, dst, arrays=None, meta=None):
    """``src``'s arrays and metadata, changed by the two callbacks, written to ``dst``."""
    tensors = load_file(str(src))
    with open(src, "rb") as f:
        n = int.from_bytes(f.read(8), "little")
        info = json.loads(json.loads(f.read(n))["__metadata__"][META_KEY])
    tensors = arrays(tensors) if arrays else tensors
    info = meta(info) if meta else info
    save_file(tensors, str(dst), metadata={META_KEY: json.dumps(info)})
    return dst


def _set(d, **kw):
    d.update(kw)
    return d


def _with(tensors, name, value):
    tensors[name] = value
    return tensors


CASES = {
    "not safetensors": (
        lambda p: p.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{}garbage"),
        "not a safetensors",
    ),
    "no metadata": (
        lambda p: save_file({"a": np.zeros(2, np.float32)}, str(p)),
        "no mhri-replay metadata",
    ),
    "wrong version": (
        lambda p: _rewrite(default_weights_path(), p, meta=lambda m: _set(m, version=99)),
        "version 99",
    ),
    "a NaN": (
        lambda p: _rewrite(
            default_weights_path(),
            p,
            arrays=lambda t: _with(t, "step.w_in", np.full_like(t["step.w_in"], np.nan)),
        ),
        "NaN",
    ),
    "a wrong shape": (
        lambda p: _rewrite(
            default_weights_path(),
            p,
            arrays=lambda t: _with(t, "step.w_in", np.zeros((3, 3), np.float32)),
        ),
        "does not fit",
    ),
    "an array it does not use": (
        lambda p: _rewrite(
            default_weights_path(), p, arrays=lambda t: _with(t, "extra", np.zeros(1, np.float32))
        ),
        "does not use",
    ),
    "a float64 array": (
        lambda p: _rewrite(
            default_weights_path(),
            p,
            arrays=lambda t: _with(t, "step.w_in", t["step.w_in"].astype(np.float64)),
        ),
        "not of type",
    ),
    "a huge declared size": (
        lambda p: _rewrite(
            default_weights_path(),
            p,
            meta=lambda m: _set(m, model_args={**m["model_args"], "d_model": 1 << 40}),
        ),
        "out of range",
    ),
    "more positions than it holds": (
        lambda p: _rewrite(
            default_weights_path(),
            p,
            meta=lambda m: _set(m, model_args={**m["model_args"], "n_positions": 65536}),
        ),
        "positions of width",
    ),
    "the wide path dropped": (
        lambda p: _rewrite(
            default_weights_path(),
            p,
            meta=lambda m: _set(m, step={"dict": {**m["step"]["dict"], "wide": False}}),
        ),
        "wide path",
    ),
    "a method's name": (
        lambda p: _rewrite(
            default_weights_path(),
            p,
            meta=lambda m: _set(m, step={"dict": {**m["step"]["dict"], "decide": 1}}),
        ),
        "field 'decide'",
    ),
    "a deep structure": (
        lambda p: _rewrite(
            default_weights_path(),
            p,
            meta=lambda m: _set(
                m,
                step={
                    "dict": {
                        **m["step"]["dict"],
                        "x": {"list": [{"list": [{"list": [{"list": [{"list": [1]}]}]}]}]},
                    }
                },
            ),
        ),
        "nested deeper",
    ),
}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_a_bad_weights_file_is_one_clear_error(case, tmp_path):
    make, message = CASES[case]
    path = tmp_path / "bad.safetensors"
    make(path)
    with pytest.raises(ModelError, match=message):
        read_weights(path)
    assert main([str(LOG), "--model", str(path), "--save", str(tmp_path / "x.rrd")]) == 2


def test_export_refuses_a_model_without_its_network(tmp_path):
    with pytest.raises(ModelError, match="no network"):
        export_weights(read_weights(default_weights_path()), tmp_path / "x.safetensors")


@pytest.mark.parametrize(
    "over",
    [
        {"people": "crops", "video": "cnn"},
        {"people": "faces", "video": "cnn"},
        {"people": "faces", "video": "none"},
        {"people": "faces", "video": "none", "wide": True, "wide_text": True},
    ],
    ids=["crops_and_frames", "faces_and_frames", "faces", "faces_wide"],
)
def test_each_kind_of_people_and_video_round_trips(over, tmp_path, checkpoint):
    """A network reading head crops or face features, with frame tokens or without,
    written as a weights-only file and read back, decides as the network does."""
    from dataclasses import replace

    from mhri_replay.model.network import WhomToRespond

    torch.manual_seed(0)
    frames = replace(checkpoint.frames, pixels=True, head_crop=16)
    cfg = replace(checkpoint.config, frames=frames, **over)
    model = WhomToRespond(cfg).eval()
    if model.wide is not None:  # as large as a trained wide path's: a wrong input shows
        torch.nn.init.normal_(model.wide.weight, std=1.0)
    loaded = replace(checkpoint, model=model, path=None)
    path = export_weights(loaded, tmp_path / "m.safetensors")
    back = read_weights(path)
    assert back.config == cfg
    log = SessionLog(LOG)
    a, b = list(predict_log(back, log)), list(predict_log(loaded, log))
    assert len(a) == len(b) > 0
    assert [p.response_probs for p in a] == [p.response_probs for p in b]


def test_a_version_1_file_reads_with_its_old_names(checkpoint, tmp_path):
    """A weights file of version 1, whose head-crop encoder's constants were named for
    faces (``weights.RENAMED``), reads and decides as it did; a version from the future
    is refused with the command that writes this one."""
    from dataclasses import replace

    from mhri_replay.model.network import WhomToRespond
    from mhri_replay.model.weights import FORMAT_VERSION, RENAMED

    torch.manual_seed(0)
    cfg = replace(
        checkpoint.config,
        frames=replace(checkpoint.frames, pixels=True, head_crop=16),
        people="crops",
    )
    loaded = replace(checkpoint, model=WhomToRespond(cfg).eval(), path=None)
    new = export_weights(loaded, tmp_path / "v2.safetensors")
    old_names = {v: k for k, v in RENAMED[2].items()}

    def as_version_1(m):
        step = {old_names.get(k, k): v for k, v in m["step"]["dict"].items()}
        assert {"w_face1", "half", "face_encoder", "empty_faces"} <= set(step)
        return _set(m, version=1, step={"dict": step})

    old = _rewrite(new, tmp_path / "v1.safetensors", meta=as_version_1)
    assert (
        FORMAT_VERSION == 2
        and read_weights(old).weights.fields().keys() == read_weights(new).weights.fields().keys()
    )
    log = SessionLog(LOG)
    assert [p.response_probs for p in predict_log(read_weights(old), log)] == [
        p.response_probs for p in predict_log(loaded, log)
    ]
    future = _rewrite(new, tmp_path / "v3.safetensors", meta=lambda m: _set(m, version=3))
    with pytest.raises(ModelError, match="version 3 is not 1..2.*mhri-replay fold"):
        read_weights(future)


def test_a_model_file_with_the_people_encoder_named_faces_loads(checkpoint, tmp_path):
    """A .pt written when the people encoder was ``fusion.faces`` loads, with the same
    weights under the new name."""
    ckpt = torch.load(default_model_path(), map_location="cpu", weights_only=True)
    old = {k.replace("fusion.people.", "fusion.faces."): v for k, v in ckpt["model"].items()}
    assert any(k.startswith("fusion.faces.") for k in old)
    torch.save({**ckpt, "model": old}, tmp_path / "old.pt")
    back = load_checkpoint(tmp_path / "old.pt").model.state_dict()
    assert not any(k.startswith("fusion.faces.") for k in back)
    for k, v in checkpoint.model.state_dict().items():
        assert torch.equal(back[k], v), k
