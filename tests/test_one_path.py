"""One path from an utterance to the model: the training cache and streaming give the
same inputs and the same decisions, and a replayed decision is eval's decision."""

from __future__ import annotations

import pytest
import torch
from conftest import SAMPLE_LOGS

from mhri_replay.checkpoint import load_checkpoint
from mhri_replay.dataset import load_session
from mhri_replay.evaluate import evaluate_logs
from mhri_replay.inputs import CAMERAS
from mhri_replay.log_reader import SessionLog
from mhri_replay.predict import StreamingPredictor, predict_log, predict_session, session_inputs
from mhri_replay.replay import replay_session

LOGS = sorted(SAMPLE_LOGS.glob("*.mcap"))


@pytest.fixture(scope="module")
def model():
    return load_checkpoint()  # the shipped model


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MHRI_CACHE", str(tmp_path / "cache"))


@pytest.mark.parametrize("path", LOGS, ids=lambda p: p.name)
def test_training_cache_and_streaming_give_identical_inputs(path, model, cache):
    log = SessionLog(path)
    decoded = load_session(path, model.frames)  # decodes the log and writes the cache
    cached = load_session(path, model.frames)  # reads the cache entry back
    streaming = StreamingPredictor(model, log.info, log.where)
    windows = list(log.windows(CAMERAS))
    assert len(windows) == len(decoded) == len(cached) > 0
    for data in (decoded, cached):
        rows = session_inputs(data, model.text, model.video)
        fresh = StreamingPredictor(model, log.info, log.where)
        for t, w in enumerate(windows):
            step = fresh.inputs(w)
            assert set(step) == set(rows)
            for key, value in step.items():
                assert value.dtype == rows[key].dtype, (key, t)
                row = rows[key] if rows[key].dim() == 0 else rows[key][t]  # 0-d: a session's
                assert torch.equal(value, row), (path.name, key, t)
    assert [w.utterance.id for w in windows] == decoded.utterance_ids
    assert streaming.ids == decoded.ids


@pytest.mark.parametrize("path", LOGS, ids=lambda p: p.name)
def test_decisions_from_the_cache_equal_streaming_and_replay_equals_eval(path, model, cache):
    log = SessionLog(path)
    streamed = list(predict_log(model, log))
    from_cache = predict_session(model, load_session(path, model.frames), log.info)
    assert [p.respond_to for p in from_cache] == [p.respond_to for p in streamed]
    for a, b in zip(from_cache, streamed, strict=True):
        assert a.response_probs == pytest.approx(b.response_probs, abs=1e-6)
        assert a.speaker == b.speaker and a.listeners == b.listeners

    replayed, _ = replay_session(model, log, tsne=False)
    df, _ = evaluate_logs(model, [str(path)])
    evaluated = df[df.method == model.name].set_index("utterance_id")["response_pred"]
    assert len(evaluated) > 0
    by_id = {u.utterance.id: u.response for u in replayed.utterances}
    assert {uid: by_id[uid] for uid in evaluated.index} == evaluated.to_dict()
