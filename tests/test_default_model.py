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
