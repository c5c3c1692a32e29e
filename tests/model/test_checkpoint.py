"""Checkpoints round-trip; arbitrary pickled objects and a mismatched label space are refused."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from factory import write_corpus, write_session

from mhri_replay.cli import main
from mhri_replay.core.errors import ModelError
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.checkpoint import load_checkpoint
from mhri_replay.model.predict import predict_log


@pytest.fixture
def trained(tmp_path, monkeypatch) -> tuple[Path, Path]:
    monkeypatch.setenv("MHRI_CACHE", str(tmp_path / "cache"))
    logs = tmp_path / "logs"
    write_corpus(logs, n=2, n_utts=6)
    out = tmp_path / "m.pt"
    assert (
        main(
            [
                "train",
                str(logs),
                "--out",
                str(out),
                "--epochs",
                "2",
                "--threads",
                "1",
                "--no-progress",
            ]
        )
        == 0
    )
    return out, logs


class Payload:
    """Any class at all: weights_only loading must refuse to rebuild it."""

    def __reduce__(self):
        return (print, ("this would run on load",))


@pytest.mark.slow
def test_checkpoint_round_trips_with_weights_only(trained):
    path, logs = trained
    raw = torch.load(path, map_location="cpu", weights_only=True)
    for key in (
        "model",
        "model_args",
        "priors",
        "response_classes",
        "corpus",
        "metrics",
        "frames",
        "text_encoder",
        "video_encoder",
        "reference",
    ):
        assert key in raw
    assert len(raw["corpus"]["fingerprint"]) == 64
    assert raw["reference"]["scene_embedding"].shape[1] == 2
    a, b = load_checkpoint(path), load_checkpoint(path)
    log = SessionLog(sorted(logs.glob("*.mcap"))[0])
    pa, pb = list(predict_log(a, log)), list(predict_log(b, log))
    assert [p.response_probs for p in pa] == [p.response_probs for p in pb]
    assert pa[0].scene_feature.shape == (a.config.d_model,)
    for k, v in a.model.state_dict().items():
        torch.testing.assert_close(v, raw["model"][k])


@pytest.mark.slow
def test_checkpoint_with_arbitrary_objects_is_refused(trained, tmp_path):
    path, _ = trained
    ckpt = torch.load(path, weights_only=True)
    ckpt["metrics"] = {"x": Payload()}
    evil = tmp_path / "evil.pt"
    torch.save(ckpt, evil)
    with pytest.raises(ModelError, match="carries arbitrary Python objects; refusing to load it"):
        load_checkpoint(evil)


def test_a_file_that_is_not_a_checkpoint_is_refused(tmp_path):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model")
    with pytest.raises(ModelError, match="refusing to load it"):
        load_checkpoint(junk)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    with pytest.raises(ModelError, match="not a mhri-replay checkpoint"):
        load_checkpoint(other)


@pytest.mark.slow
def test_label_space_mismatch_is_refused_with_a_clear_message(trained, tmp_path, capsys):
    path, _ = trained
    three = write_session(tmp_path / "three.mcap", seed=5, n_utts=6, humans=3)
    with pytest.raises(
        ModelError, match="has 3 humans but model 'm' was trained on sessions with at most 2"
    ):
        load_checkpoint(path).check_fits(SessionLog(three).info, str(three))
    assert main(["eval", str(three), "--model", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "3 humans" in err and "Traceback" not in err
