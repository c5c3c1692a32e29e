"""The model on real conversations: mpgt dialogue transcripts imported, cross-validated
with real training, evaluated and replayed; the transcript's speaker and the text cues
as the model reads them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mhri_replay.cli import main
from mhri_replay.inputs.session import CUES, text_cues
from mhri_replay.logs.reader import SessionLog

MPGT = Path(__file__).resolve().parents[2] / "tests" / "data" / "real" / "mpgt"
PEOPLE = "id,role,name,aliases\nA,human,,LP;LC\nB,human,,RP;RC\nrobot,robot,ARI,\n"
CONVOS = ("convo1", "convo2", "convo3", "convo4")


@pytest.fixture(scope="module")
def convos(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("mpgt")
    people = root / "people.csv"
    people.write_text(PEOPLE)
    logs = root / "logs"
    for name in CONVOS:
        assert (
            main(
                [
                    "record",
                    "import",
                    "-p",
                    str(people),
                    "--blank-video",
                    "32x24@1",
                    "-t",
                    str(MPGT / f"{name}.txt"),
                    "--respond-from-next-turn",
                    "-o",
                    str(logs / f"{name}.mcap"),
                ]
            )
            == 0
        )
    model, table = root / "m.pt", root / "cv.json"
    assert (
        main(
            [
                "train",
                str(logs),
                "--folds",
                "2",
                "--epochs",
                "2",
                "--size",
                "32x24",
                "--frames",
                "1",
                "--head-crop",
                "0",
                "--threads",
                "1",
                "--no-progress",
                # two training conversations a fold: none to spare for early stopping
                "--no-wide",
                "--validation",
                "0",
                "--json",
                str(table),
                "--out",
                str(model),
            ]
        )
        == 0
    )
    return {"root": root, "logs": logs, "model": model, "cv": json.loads(table.read_text())}


def human_turns(path: Path) -> int:
    utts, anns = SessionLog(path).labels()
    return sum(anns[u.id].speaker != "robot" for u in utts)


@pytest.mark.slow
def test_cross_validation_scores_every_human_turn_without_gaze(convos):
    methods = convos["cv"]["methods"]
    n = sum(human_turns(p) for p in sorted(convos["logs"].glob("*.mcap")))
    assert {"full", "full:speaker_unknown", "gaze_rule", "text_rule", "majority"} <= set(methods)
    for row in methods.values():
        assert row["n"] == row["n (no gaze)"] == n > 0
        assert row["n (G != L)"] == row["n (G = L)"] == 0
        assert row["AC (G != L)"] is None and row["AC"] == pytest.approx(row["AC (no gaze)"])
    # Speakers come from the transcript: known, the model names them.
    assert methods["full"]["speaker accuracy"] > methods["full:speaker_unknown"]["speaker accuracy"]
    assert methods["full"]["listener F1"] is None  # listeners were not annotated


@pytest.mark.slow
def test_eval_and_info_of_a_real_conversation(convos, capsys, tmp_path):
    log = convos["logs"] / "convo1.mcap"
    assert main(["info", str(log)]) == 0
    out = capsys.readouterr().out
    assert "no gaze annotation 21" in out and "robot utterance 15" in out
    table = tmp_path / "e.json"
    assert (
        main(
            [
                "eval",
                str(log),
                "--model",
                str(convos["model"]),
                "--json",
                str(table),
                "--predictions",
                str(tmp_path / "p.csv"),
            ]
        )
        == 0
    )
    assert "text rule" in capsys.readouterr().out
    e = json.loads(table.read_text())
    assert e["methods"]["text_rule"]["n (no gaze)"] == 21
    # The text rule by hand: respond to the speaker iff the turn names ARI or ends in '?'.
    df = pd.read_csv(tmp_path / "p.csv")
    rule = df[df["method"] == "text_rule"]
    expected = [
        s
        if (
            "ari" in t.lower().replace(",", " ").replace(".", " ").split()
            or t.rstrip().endswith("?")
        )
        else "none"
        for t, s in zip(rule["text"], rule["speaker_true"], strict=True)
    ]
    assert list(rule["response_pred"]) == expected


@pytest.mark.slow
def test_replay_of_a_real_conversation(convos, tmp_path):
    from readback import read_rrd

    out = tmp_path / "convo2.rrd"
    assert (
        main(
            [
                str(convos["logs"] / "convo2.mcap"),
                "--model",
                str(convos["model"]),
                "--save",
                str(out),
            ]
        )
        == 0
    )
    rows = read_rrd(out)
    n = len(SessionLog(convos["logs"] / "convo2.mcap").utterances)
    transcript = [k for k in rows if k.startswith("/transcript")]
    assert transcript and sum(len(rows[k]) for k in transcript) >= n


def test_text_cues_map_names_to_the_robot_and_the_slots():
    robot, humans = frozenset({"robot", "ari"}), ["ken", None, "yui", None]
    c = text_cues("Ken, ask ARI where the lift is?", robot, humans)
    assert c.text == "name ask robot where the lift is ?"
    assert dict(zip(CUES, c.cues.tolist(), strict=True)) == {
        "question": 1.0,
        "ends with '?'": 1.0,
        "names the robot": 1.0,
        "second person": 0.0,
        "names a human": 1.0,
    }
    assert c.named.tolist() == [1.0, 0.0, 0.0, 0.0]
    plain = text_cues("thank you yui", robot, humans)
    assert plain.cues[0] == plain.cues[2] == 0.0 and plain.cues[3] == 1.0
    assert np.flatnonzero(plain.named).tolist() == [2]


@pytest.mark.slow
def test_fine_tuning_starts_from_a_model_and_takes_its_inputs(convos, tmp_path, capsys):
    import torch

    from mhri_replay.model.checkpoint import load_checkpoint
    from mhri_replay.model.network import WhomToRespond

    out, table = tmp_path / "ft.pt", tmp_path / "ft.json"
    assert (
        main(
            [
                "train",
                str(convos["logs"]),
                "--init",
                str(convos["model"]),
                "--folds",
                "2",
                "--epochs",
                "1",
                "--lr",
                "1e-4",
                "--seed",
                "1",
                "--threads",
                "1",
                "--no-progress",
                "--validation",
                "0",
                "--json",
                str(table),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert json.loads(table.read_text())["methods"]["full"]["n"] > 0
    base, tuned = load_checkpoint(convos["model"]), load_checkpoint(out)
    assert tuned.frames == base.frames and tuned.text.spec == base.text.spec
    # One epoch at a small lr moves the weights a little from the model's; fresh weights of
    # that seed are far from them.
    torch.manual_seed(1)
    fresh = WhomToRespond(base.config).state_dict()
    wb, wt = base.model.state_dict(), tuned.model.state_dict()

    def dist(w):
        return max(float((w[k] - wb[k]).abs().max()) for k in wb if wb[k].is_floating_point())

    assert 0 < dist(wt) < 0.05 < dist(fresh)
    capsys.readouterr()
    assert (
        main(
            [
                "train",
                str(convos["logs"]),
                "--init",
                str(convos["model"]),
                "--size",
                "64x48",
                "--out",
                str(tmp_path / "x.pt"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--size" in err[0] and "--init" in err[0]
    assert not (tmp_path / "x.pt").exists()


@pytest.mark.slow
def test_wide_path_starts_from_a_logistic_regression_of_the_real_turns(convos):
    """The wide path begins as a logistic regression of "respond at all" on the cues and
    the turn context, its L2 strength chosen by an inner CV: on these real turns a
    question ending in '?' raises the respond logit, and the path alone predicts the
    training turns at least as well as the majority class."""
    from mhri_replay.core.vocabulary import response_classes
    from mhri_replay.engine.train import (
        LINEAR_CS,
        collate,
        linear_start,
        load_corpus,
        model_config,
        training_item,
    )
    from mhri_replay.inputs.encoders import text_encoder
    from mhri_replay.inputs.session import FrameConfig
    from mhri_replay.model.network import CUE_ENDS_WITH_QUESTION, ModelConfig, WhomToRespond
    from mhri_replay.model.priors import fit_priors

    frames = FrameConfig(1, 32, 24, 0)
    sessions = load_corpus([str(convos["logs"])], frames, progress=False)
    classes, text = response_classes(2), text_encoder("hashed:64")
    priors = fit_priors(sessions, classes)
    items = [training_item(s, text, None, classes, priors) for s in sessions]
    model = WhomToRespond(
        model_config(ModelConfig(video="cnn", people="crops"), frames, text, None, len(classes))
    )
    assert linear_start(model, items, 0) in LINEAR_CS
    w = model.wide.weight[0]
    assert w[CUE_ENDS_WITH_QUESTION] > 0
    right = total = answered = 0
    for it in items:
        b = collate([it])
        logit = model.wide(model.wide_inputs(b))[0, :, 0]
        scored = (it["response"] >= 0) & ~it["is_robot"].bool()
        y = it["response"][scored] != 0
        right += int(((logit[scored] > 0) == y).sum())
        total, answered = total + int(scored.sum()), answered + int(y.sum())
    assert right / total >= max(answered, total - answered) / total
