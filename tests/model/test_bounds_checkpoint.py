"""Bounds on checkpoints: every size a model file declares is checked before anything is
built, and every malformed entry is one line, through the real `eval` and `replay`
commands. The files are the shipped default model with one entry changed, as an
attacker would change it (saved with torch.save: plain tensors and values only)."""

from __future__ import annotations

import copy
import resource

import pytest
import torch
from conftest import write_log
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mhri_replay.cli import main
from mhri_replay.core.errors import ModelError
from mhri_replay.model.checkpoint import default_model_path, load_checkpoint


@pytest.fixture(scope="module")
def base() -> dict:
    return torch.load(default_model_path(), weights_only=True)


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    return write_log(tmp_path_factory.mktemp("ckpt") / "s.mcap", seconds=3).path


def with_change(ckpt: dict, change) -> dict:
    out = copy.deepcopy(ckpt)
    change(out)
    return out


def _set(*keys, value):
    def change(c):
        d = c
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value

    return change


def _nan_weight(c):
    name = next(iter(c["model"]))
    c["model"][name] = c["model"][name].clone().fill_(float("nan"))


CHANGES = {
    "max_humans_30": _set("max_humans", value=30),
    "max_humans_abc": _set("max_humans", value="abc"),
    "max_humans_bool": _set("max_humans", value=True),
    "d_model_4096_x48_layers": lambda c: c["model_args"].update(d_model=4096, n_layer=48),
    "d_model_4096_x32_layers": lambda c: c["model_args"].update(
        d_model=4096, n_layer=32, n_head=32
    ),
    "n_positions_10_9": _set("model_args", "n_positions", value=10**9),
    "text_dim_2_17": _set("model_args", "text_dim", value=1 << 17),
    "model_args_list": _set("model_args", value=[1, 2]),
    "text_hashed_abc": _set("text_encoder", value="hashed:abc"),
    "text_hashed_5": _set("text_encoder", value="hashed:5"),
    "text_hashed_64": _set("text_encoder", value="hashed:64"),
    "video_123": _set("video_encoder", value=123),
    "video_unknown": _set("video_encoder", value="vit"),
    "priors_missing": lambda c: c["priors"].pop("response"),
    "priors_wrong_shape": _set("priors", "response", value=torch.ones(3, 3)),
    "priors_nan": _set("priors", "speaker_transition", value=torch.full((6, 5), float("nan"))),
    "priors_not_dict": _set("priors", value=[1.0]),
    "weights_nan": _nan_weight,
    "weight_not_tensor": lambda c: c["model"].update(extra=5),
    "reference_incomplete": lambda c: c["reference"].pop("scene_labels"),
    "reference_shapes": _set("reference", "response_embedding", value=torch.zeros(3, 2)),
    "reference_not_dict": _set("reference", value=[1]),
    "dropout_nan": _set("model_args", "dropout", value=float("nan")),
    "frames_huge": _set("frames", "frames_per_camera", value=10**6),
    "response_classes_garbage": _set("response_classes", value=7),
}


@pytest.mark.parametrize("name", sorted(CHANGES))
def test_a_malformed_checkpoint_is_one_line(tmp_path, capsys, base, small_log, name):
    bad = tmp_path / f"{name}.pt"
    torch.save(with_change(base, CHANGES[name]), bad)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    rc = main(["eval", str(small_log), "--model", str(bad)])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and err.count("\n") == 1, err
    assert str(bad) in err and "Traceback" not in err
    grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    assert grown_mb < 300, f"refusing it took {grown_mb:.0f} MB more"


def test_replay_refuses_it_too(tmp_path, capsys, base, small_log):
    bad = tmp_path / "m.pt"
    torch.save(with_change(base, CHANGES["max_humans_30"]), bad)
    rc = main([str(small_log), "--model", str(bad), "--save", str(tmp_path / "r.rrd")])
    err = capsys.readouterr().err
    assert rc == 2 and "max_humans" in err and not (tmp_path / "r.rrd").exists()


def test_the_unchanged_model_loads(tmp_path, base):
    torch.save(base, tmp_path / "same.pt")
    assert load_checkpoint(tmp_path / "same.pt").max_humans == base["max_humans"]


_KEYS = [
    "d_model",
    "n_head",
    "n_layer",
    "n_queries",
    "n_positions",
    "text_dim",
    "video_dim",
    "video_tokens",
    "response_state",
    "n_responses",
]


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    key=st.sampled_from(_KEYS),
    value=st.one_of(
        st.integers(-2, 2**40),
        st.floats(allow_nan=True),
        st.text(max_size=5),
        st.none(),
        st.booleans(),
    ),
)
@pytest.mark.slow
def test_any_declared_size_loads_or_is_one_model_error(tmp_path_factory, base, key, value):
    """A declared size of any value: the model loads (it fits its weights) or the load
    is one ModelError, found before anything of that size is built."""
    path = tmp_path_factory.mktemp("ck") / "m.pt"
    torch.save(with_change(base, _set("model_args", key, value=value)), path)
    try:
        load_checkpoint(path)
    except ModelError as e:
        assert "\n" not in str(e)
