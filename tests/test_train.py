"""Real training on a tiny corpus: the loss goes down, runs are reproducible, CV and eval
print Table I and write their outputs."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from model_fixtures import write_corpus  # noqa: E402

from mhri_replay.cli import main  # noqa: E402
from mhri_replay.engine.train import TrainConfig, fit  # noqa: E402
from mhri_replay.inputs.dataset import load_session  # noqa: E402
from mhri_replay.inputs.session import FrameConfig  # noqa: E402
from mhri_replay.model.features import text_encoder  # noqa: E402
from mhri_replay.model.losses import LossConfig  # noqa: E402


@pytest.fixture
def logs(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("MHRI_CACHE", str(tmp_path / "cache"))
    write_corpus(tmp_path / "logs", n=4, n_utts=8)
    return tmp_path / "logs"


def test_short_training_lowers_the_loss_and_is_reproducible(logs):
    frames, text = FrameConfig(2, 48, 32), text_encoder()
    sessions = [load_session(p, frames) for p in sorted(logs.glob("*.mcap"))]
    tc = TrainConfig(lr=3e-3, epochs=15, batch_size=2, threads=1)
    history = fit(sessions, frames, text, None, tc, LossConfig(), progress=False).metrics["history"]
    first, last = history[0]["loss"], history[-1]["loss"]
    assert last < 0.8 * first, (first, last)
    again = fit(sessions, frames, text, None, tc, LossConfig(), progress=False)
    assert again.metrics["train"]["loss"] == pytest.approx(last, rel=1e-5)


def test_cross_validation_and_eval_print_table_one(logs, tmp_path, capsys):
    table, preds, model = tmp_path / "t.json", tmp_path / "p.csv", tmp_path / "m.pt"
    rc = main(["train", str(logs), "--folds", "2", "--epochs", "2", "--size", "48x32",
               "--frames", "2", "--variants", "full,text_only", "--json", str(table),
               "--predictions", str(preds), "--out", str(model), "--threads", "1",
               "--no-progress"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "Table I" in out and "gaze if-then rule" in out and "majority class" in out
    t = json.loads(table.read_text())
    assert set(t["methods"]) == {"full", "full:speaker_unknown", "text_only",
                              "text_only:speaker_unknown", "gaze_rule", "text_rule", "majority"}
    assert t["methods"]["gaze_rule"]["AC"] == pytest.approx(100.0)  # the fixture's gaze is exact
    df = pd.read_csv(preds)
    assert {"session", "utterance_id", "response_true", "response_pred", "correct", "failure",
            "aligned", "method", "fold"} <= set(df.columns)
    wrong = df[~df["correct"]]
    assert (wrong["failure"] != "").all()
    rc = main(["eval", str(logs), "--model", str(model), "--json", str(tmp_path / "e.json"),
               "--predictions", str(tmp_path / "e.parquet")])
    assert rc == 0
    e = json.loads((tmp_path / "e.json").read_text())
    assert e["methods"]["m"]["n"] == e["methods"]["gaze_rule"]["n"] > 0
    assert e["methods"]["m"]["model ms (median)"] > 0
    assert len(pd.read_parquet(tmp_path / "e.parquet")) == 4 * e["methods"]["m"]["n"]


def test_bad_arguments_give_one_line(logs, capsys):
    assert main(["train", str(logs), "--folds", "2", "--variants", "nope"]) == 2
    assert "unknown variant" in capsys.readouterr().err
    assert main(["train", str(logs)]) == 2
