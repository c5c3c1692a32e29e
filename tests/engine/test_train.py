"""Real training on a tiny corpus: the loss goes down, runs are reproducible, CV and eval
print Table I and write their outputs."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from factory import write_corpus

from mhri_replay.cli import main
from mhri_replay.core.errors import ConfigError
from mhri_replay.engine.train import TrainConfig, fit
from mhri_replay.inputs.dataset import load_session
from mhri_replay.inputs.encoders import text_encoder
from mhri_replay.inputs.session import FrameConfig
from mhri_replay.model.config import ModelConfig
from mhri_replay.model.losses import LossConfig


@pytest.fixture
def logs(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("MHRI_CACHE", str(tmp_path / "cache"))
    write_corpus(tmp_path / "logs", n=4, n_utts=8)
    return tmp_path / "logs"


@pytest.mark.slow
def test_short_training_lowers_the_loss_and_is_reproducible(logs):
    frames, text = FrameConfig(2, 48, 32), text_encoder()
    sessions = [load_session(p, frames) for p in sorted(logs.glob("*.mcap"))]
    tc = TrainConfig(lr=3e-3, epochs=15, batch_size=2, threads=1, validation=0.0)
    cfg = ModelConfig(video="cnn", people="crops", wide=False)  # the frames through the CNN
    history = fit(sessions, frames, text, None, tc, LossConfig(), cfg, progress=False).metrics[
        "history"
    ]
    first, last = history[0]["loss"], history[-1]["loss"]
    assert last < 0.8 * first, (first, last)
    again = fit(sessions, frames, text, None, tc, LossConfig(), cfg, progress=False)
    assert again.metrics["train"]["loss"] == pytest.approx(last, rel=1e-5)


@pytest.mark.slow
def test_cross_validation_and_eval_print_table_one(logs, tmp_path, capsys):
    table, preds, model = tmp_path / "t.json", tmp_path / "p.csv", tmp_path / "m.pt"
    rc = main(
        [
            "train",
            str(logs),
            "--folds",
            "2",
            "--epochs",
            "2",
            "--size",
            "48x32",
            "--frames",
            "2",
            "--variants",
            "full,text_only",
            "--json",
            str(table),
            "--predictions",
            str(preds),
            "--out",
            str(model),
            "--threads",
            "1",
            "--no-progress",
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "Table I" in out and "gaze if-then rule" in out and "majority class" in out
    # The table wraps by design: every line fits 100 columns, every column is printed.
    assert max(map(len, out.splitlines())) <= 100
    assert all(c in out for c in ("AC (G != L)", "listener F1", "total ms (p99)"))
    t = json.loads(table.read_text())
    assert set(t["methods"]) == {
        "full",
        "full:speaker_unknown",
        "text_only",
        "text_only:speaker_unknown",
        "gaze_rule",
        "text_rule",
        "majority",
    }
    assert t["methods"]["gaze_rule"]["AC"] == pytest.approx(100.0)  # the fixture's gaze is exact
    df = pd.read_csv(preds)
    assert {
        "session",
        "utterance_id",
        "response_true",
        "response_pred",
        "correct",
        "failure",
        "aligned",
        "method",
        "fold",
    } <= set(df.columns)
    wrong = df[~df["correct"]]
    assert (wrong["failure"] != "").all()
    rc = main(
        [
            "eval",
            str(logs),
            "--model",
            str(model),
            "--json",
            str(tmp_path / "e.json"),
            "--predictions",
            str(tmp_path / "e.parquet"),
        ]
    )
    assert rc == 0
    e = json.loads((tmp_path / "e.json").read_text())
    assert e["methods"]["m"]["n"] == e["methods"]["gaze_rule"]["n"] > 0
    assert e["methods"]["m"]["model ms (median)"] > 0
    rows = pd.read_parquet(tmp_path / "e.parquet")
    assert len(rows[rows.scored]) == 4 * e["methods"]["m"]["n"]  # every utterance, scored or not


@pytest.mark.slow
def test_bad_arguments_give_one_line(logs, capsys):
    assert main(["train", str(logs), "--folds", "2", "--variants", "nope"]) == 2
    assert "unknown variant" in capsys.readouterr().err
    assert main(["train", str(logs)]) == 2


@pytest.mark.slow
def test_early_stopping_keeps_the_epoch_that_scores_the_held_out_sessions_best(logs):
    from mhri_replay.core.threads import compute_threads
    from mhri_replay.core.vocabulary import response_classes
    from mhri_replay.engine.train import (
        early_stopping_split,
        held_out_accuracy,
        model_config,
        train_model,
        training_item,
    )
    from mhri_replay.model.priors import fit_priors

    frames, text = FrameConfig(1, 32, 24, head_crop=0), text_encoder("hashed:64")
    sessions = [load_session(p, frames) for p in sorted(logs.glob("*.mcap"))]
    classes = response_classes(max(s.n_humans for s in sessions))
    priors = fit_priors(sessions, classes)
    items = [training_item(s, text, None, classes, priors) for s in sessions]
    train, held = early_stopping_split(items, 0.25, 0)
    assert len(held) == 1 and len(train) == 3 and not any(h is t for h in held for t in train)
    cfg = model_config(ModelConfig(video="cnn", people="crops"), frames, text, None, len(classes))
    tc = TrainConfig(lr=3e-3, epochs=3, batch_size=2, threads=1, validation=0.25)
    with compute_threads(1):
        model, history = train_model(items, cfg, tc, LossConfig(), progress=False)
    scores = [h["held_out_accuracy"] for h in history]
    best = history[-1]["best_held_out_accuracy"]
    assert 0 <= history[-1]["best_epoch"] <= 3 and best >= max(scores)
    assert held_out_accuracy(model, held) == pytest.approx(best)  # the kept weights score it
    with pytest.raises(ConfigError):
        TrainConfig(validation=1.0)


def test_a_real_transcript_given_another_sessions_faces_is_seen_as_filmed():
    import numpy as np
    import torch

    from mhri_replay.engine.train import augment

    faces = torch.zeros(2, 3, 4, 5)
    faces[1] = 1.0  # the second session has video and faces; the first is a transcript
    batch = {
        "timing": torch.zeros(2, 3, 4),
        "known_speaker": torch.ones(2, 3, dtype=torch.long),
        "video_absent": torch.tensor([True, False]),
        "faces": faces,
        "audio": torch.zeros(2, 3, 3),
    }
    tc = TrainConfig(hide_speaker=0.0, blank_video=0.0, shuffle_faces=1.0)
    out = augment(batch, tc, np.random.default_rng(0))
    assert out["faces"][0].eq(1.0).all() and out["faces"][1].eq(0.0).all()  # swapped
    assert out["video_absent"].tolist() == [False, False]  # the transcript seen as filmed
    kept = augment(
        batch,
        TrainConfig(hide_speaker=0.0, blank_video=0.0, shuffle_faces=0.0),
        np.random.default_rng(0),
    )
    assert kept["video_absent"].tolist() == [True, False] and torch.equal(kept["faces"], faces)


def test_the_shuffle_can_be_drawn_for_placeholder_sessions_only():
    import numpy as np
    import torch

    from mhri_replay.engine.train import augment

    faces = torch.zeros(2, 3, 4, 5)
    faces[1] = 1.0  # the first session a transcript (placeholder video), the second filmed
    batch = {
        "timing": torch.zeros(2, 3, 4),
        "known_speaker": torch.ones(2, 3, dtype=torch.long),
        "video_absent": torch.tensor([True, False]),
        "faces": faces,
        "audio": torch.zeros(2, 3, 3),
    }
    tc = TrainConfig(
        hide_speaker=0.0, blank_video=0.0, shuffle_faces=1.0, shuffle_placeholder_only=True
    )
    out = augment(batch, tc, np.random.default_rng(0))
    assert out["faces"][0].eq(1.0).all()  # the transcript seen with the filmed faces
    assert out["faces"][1].eq(1.0).all()  # the filmed session keeps its own
    assert out["video_absent"].tolist() == [False, False]
