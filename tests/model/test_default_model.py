"""The model shipped in the package must load and fit the code and the sample logs."""

from __future__ import annotations

import math

from conftest import SAMPLE_LOGS

from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.checkpoint import default_model_path, load_checkpoint
from mhri_replay.model.predict import predict_log


def test_shipped_model_predicts_every_utterance_of_a_sample_log():
    assert default_model_path().stat().st_size < 8 << 20  # a few MB, kept in git
    model = load_checkpoint(None)
    log = SessionLog(SAMPLE_LOGS / "casual_01.mcap")
    model.check_fits(log.info, log.where)
    preds = list(predict_log(model, log))
    assert [p.utterance_id for p in preds] == [u.id for u in log.utterances]
    for p in preds:
        assert math.isclose(sum(p.response_probs.values()), 1.0, abs_tol=1e-4)
        assert p.speaker in log.info.participant_ids
        assert p.respond == bool(p.respond_to)
    assert model.reference, "the shipped model carries no t-SNE reference map"


def test_model_options_take_a_bundled_model_by_name(tmp_path, monkeypatch, capsys):
    """`--model default` wherever a model is taken, `--model NAME` for any model of the
    package's models/ folder; a name that is neither a file nor bundled is one line."""
    import shutil

    from mhri_replay.cli import main
    from mhri_replay.model import checkpoint

    # a bundled name is its weights-only file (no torch), its .pt where training asks
    assert checkpoint.model_file("default") == checkpoint.default_weights_path()
    assert checkpoint.model_file(None) == checkpoint.default_weights_path()
    assert checkpoint.model_file("default", torch_checkpoint=True) == default_model_path()
    assert checkpoint.model_file("default.pt") == default_model_path()
    assert "default" in checkpoint.bundled_models()
    log = str(SAMPLE_LOGS / "casual_01.mcap")
    assert main(["eval", log, "--model", "default", "--workers", "1", "--no-progress"]) == 0
    models = tmp_path / "models"
    models.mkdir()
    shipped = default_model_path()
    shutil.copy(shipped, models / "second.pt")
    monkeypatch.setattr(checkpoint, "MODELS_DIR", models)
    assert (
        main(
            [
                "diff",
                "--model",
                "second",
                "--model",
                str(shipped),
                log,
                "--save",
                str(tmp_path / "d.rrd"),
                "--json",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["failures", log, "--model", "nosuch", "--top", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "nosuch" in err and "bundled model: second" in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
