"""One path from an utterance to the model: the training cache and streaming give the
same inputs and the same decisions, and a replayed decision is eval's decision."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import SAMPLE_LOGS

from mhri_replay.engine.evaluate import evaluate_logs
from mhri_replay.engine.replay import replay_session
from mhri_replay.inputs.dataset import load_session
from mhri_replay.inputs.session import CAMERAS
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.checkpoint import load_checkpoint
from mhri_replay.model.predict import (
    StreamingPredictor,
    model_reads,
    predict_log,
    predict_session,
    session_inputs,
)

LOGS = sorted(SAMPLE_LOGS.glob("*.mcap"))


@pytest.fixture(scope="module")
def model():
    return load_checkpoint()  # the shipped model


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MHRI_CACHE", str(tmp_path / "cache"))


def assert_identical_inputs(loaded, log, datas, speech=None):
    """Every input the model reads, streamed, equals the training cache's row of it."""
    windows = list(log.windows(CAMERAS))
    for data in datas:
        assert len(windows) == len(data) > 0
        rows = session_inputs(data, loaded.text, loaded.video)
        fresh = StreamingPredictor(loaded, log.info, log.where, speech=speech)
        for t, w in enumerate(windows):
            step = fresh.inputs(w)
            assert set(step) == model_reads(loaded.config) <= set(rows)  # what it reads, no more
            for key, value in step.items():  # arrays, as the folded step reads them
                value = torch.from_numpy(np.asarray(value))
                assert value.dtype == rows[key].dtype, (key, t)
                row = rows[key] if rows[key].dim() == 0 else rows[key][t]  # 0-d: a session's
                assert torch.equal(value, row), (log.where, key, t)
        assert [w.utterance.id for w in windows] == data.utterance_ids
        assert fresh.ids == data.ids


@pytest.mark.parametrize("path", LOGS, ids=lambda p: p.name)
def test_training_cache_and_streaming_give_identical_inputs(path, model, cache):
    assert not model.config.mouth_cues and "mouth" not in model_reads(model.config)
    decoded = load_session(path, model.frames)  # decodes the log and writes the cache
    cached = load_session(path, model.frames)  # reads the cache entry back
    assert_identical_inputs(model, SessionLog(path), (decoded, cached))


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


@pytest.mark.slow
def test_a_model_with_audio_and_mouth_cues_streams_what_it_was_trained_on(tmp_path, cache):
    """Simulated sessions with a real microphone: the cues a model trained with them reads
    in streaming equal those of the training cache, and they move its decisions."""
    from conftest import REAL

    from mhri_replay.cli import main
    from mhri_replay.inputs.vad import speech_activity

    corpus = tmp_path / "corpus"
    assert (
        main(
            [
                "record",
                "synth",
                "--sessions",
                "2",
                "--seed",
                "5",
                "--config",
                "fps=4",
                "--config",
                "request_blocks=1,1",
                "--config",
                "casual_questions=1,1",
                "--mic",
                str(REAL / "pyannote_sample.wav"),
                "--out",
                str(corpus),
            ]
        )
        == 0
    )
    out = tmp_path / "cues.pt"
    assert (
        main(
            [
                "train",
                str(corpus),
                "--out",
                str(out),
                "--epochs",
                "2",
                "--threads",
                "1",
                "--audio-cues",
                "--mouth-cues",
                "--no-progress",
            ]
        )
        == 0
    )
    loaded = load_checkpoint(out)
    assert loaded.config.audio_cues and loaded.config.mouth_cues
    path = corpus / "session_000.mcap"
    log = SessionLog(path)
    data = load_session(path, loaded.frames)
    assert data.audio[:, 0].all() and data.audio[:, 1].mean() > 0.9  # the speech is heard
    assert {"audio", "mouth", "faces"} <= model_reads(loaded.config)
    assert_identical_inputs(loaded, log, (data,), speech_activity(log))
    streamed = list(predict_log(loaded, log))
    from_cache = predict_session(loaded, data, log.info)
    for a, b in zip(from_cache, streamed, strict=True):
        assert a.response_probs == pytest.approx(b.response_probs, abs=1e-6)
    # The same log without its microphone: the decisions move.
    data.audio[:] = 0
    deaf = predict_session(loaded, data, log.info)
    assert any(
        a.response_probs != pytest.approx(b.response_probs, abs=1e-4)
        for a, b in zip(deaf, from_cache, strict=True)
    )


@pytest.mark.parametrize("off", ["use_video", "use_text"])
def test_a_model_without_video_or_text_streams_only_what_it_reads(off, model, cache):
    """The shipped model's config without video (the faces topics) or without text: the
    inputs it reads and its decisions equal the cache's."""
    from dataclasses import replace

    from mhri_replay.model.network import WhomToRespond

    torch.manual_seed(0)
    loaded = replace(
        model, model=WhomToRespond(replace(model.config, **{off: False})).eval(), reference=None
    )
    path = LOGS[0]
    log = SessionLog(path)
    data = load_session(path, loaded.frames)
    assert_identical_inputs(loaded, log, (data,))
    # the shipped model reads people through the faces topics: no frame is decoded
    assert not StreamingPredictor(loaded, log.info).make_inputs.decode
    streamed = list(predict_log(loaded, log))
    from_cache = predict_session(loaded, data, log.info)
    assert [p.respond_to for p in from_cache] == [p.respond_to for p in streamed]
    for a, b in zip(from_cache, streamed, strict=True):
        assert a.response_probs == pytest.approx(b.response_probs, abs=1e-6)
