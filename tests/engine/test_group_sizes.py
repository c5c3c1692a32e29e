"""1 to 4 humans: corpora of mixed group sizes, and one model that trains on them and
replays, evaluates and diffs sessions of every size it was made for."""

from __future__ import annotations

import json

import pytest
from conftest import write_log

from mhri_replay.cli import main
from mhri_replay.core.constants import SCENARIO_TASK, SOURCE_MANUAL, SOURCE_SIMULATED
from mhri_replay.core.vocabulary import response_classes, response_name
from mhri_replay.logs.reader import SessionLog
from mhri_replay.recorders.synth.config import SimConfig
from mhri_replay.recorders.synth.simulate import session_extras, simulate_session


def test_mixed_group_sizes_and_manual_transcripts_are_drawn_per_session():
    cfg = SimConfig(seed=4, humans=1, humans_max=4, manual_transcripts=0.5)
    drawn = [session_extras(cfg, i) for i in range(40)]
    assert {n for n, _ in drawn} == {1, 2, 3, 4}
    assert 5 < sum(m for _, m in drawn) < 35
    assert drawn == [session_extras(cfg, i) for i in range(40)]  # seeded
    # Without the knobs every session has cfg.humans and an ASR transcript.
    assert {session_extras(SimConfig(seed=4, humans=3), i) for i in range(10)} == {(3, False)}
    manual = next(i for i, (_, m) in enumerate(drawn) if m)
    asr = next(i for i, (_, m) in enumerate(drawn) if not m)
    short = SimConfig(seed=4, humans=1, humans_max=4, manual_transcripts=0.5, request_blocks=(2, 2))
    m, a = simulate_session(short, manual, SCENARIO_TASK), simulate_session(short, asr)
    assert len(m.info.humans) == drawn[manual][0] and len(a.info.humans) == drawn[asr][0]
    assert {u.source for u in m.utterances} == {SOURCE_MANUAL}
    assert {u.source for u in a.utterances} == {SOURCE_SIMULATED}
    assert any(u.text.endswith("?") for u in m.utterances)
    assert not any("?" in u.text for u in a.utterances)


def test_synth_command_takes_a_range_and_refuses_a_bad_one(tmp_path, capsys):
    assert (
        main(
            ["record", "synth", "--sessions", "1", "--humans", "3-2", "--out", str(tmp_path / "x")]
        )
        == 2
    )
    assert "humans_max" in capsys.readouterr().err
    assert (
        main(
            ["record", "synth", "--sessions", "1", "--humans", "two", "--out", str(tmp_path / "y")]
        )
        == 2
    )
    assert "--humans" in capsys.readouterr().err


def test_every_subset_is_a_response_class():
    names = [response_name("ABCD"[s - 1] for s in c) for c in response_classes(4)]
    assert len(names) == 16 and names[0] == "none" and names[-1] == "A+B+C+D"
    assert {"A+C", "B+C+D"} <= set(names)


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    root = tmp_path_factory.mktemp("mixed")
    corpus = root / "corpus"
    corpus.mkdir()
    for k, humans in enumerate((1, 3, 2)):
        write_log(corpus / f"s{k}.mcap", seconds=8, humans=humans, seed=300 + k, utterance_s=1.0)
    models = []
    for seed in (0, 1):
        out = root / f"m{seed}.pt"
        assert (
            main(
                [
                    "train",
                    str(corpus),
                    "--out",
                    str(out),
                    "--epochs",
                    "2",
                    "--size",
                    "48x32",
                    "--frames",
                    "2",
                    "--seed",
                    str(seed),
                    "--threads",
                    "1",
                    "--no-progress",
                ]
            )
            == 0
        )
        models.append(out)
    one = write_log(root / "one.mcap", seconds=5, humans=1, seed=400).path
    three = write_log(root / "three.mcap", seconds=5, humans=3, seed=401).path
    four = write_log(root / "four.mcap", seconds=5, humans=4, seed=402).path
    return {"root": root, "models": models, "one": one, "three": three, "four": four}


@pytest.mark.slow
def test_a_mixed_model_evaluates_replays_and_diffs_every_size(mixed, tmp_path, capsys):
    a, b = mixed["models"]
    table = tmp_path / "t.json"
    assert (
        main(
            [
                "eval",
                str(mixed["one"]),
                str(mixed["three"]),
                "--model",
                str(a),
                "--json",
                str(table),
            ]
        )
        == 0
    )
    t = json.loads(table.read_text())
    n = sum(
        ann.speaker != "robot"
        for log in (mixed["one"], mixed["three"])
        for ann in SessionLog(log).labels()[1].values()
    )
    assert t["methods"]["m0"]["n"] == n
    assert main([str(mixed["one"]), "--model", str(a), "--save", str(tmp_path / "1.rrd")]) == 0
    assert (tmp_path / "1.rrd").stat().st_size > 0
    capsys.readouterr()
    assert (
        main(
            [
                "diff",
                "--model",
                str(a),
                "--model",
                str(b),
                str(mixed["one"]),
                str(mixed["three"]),
                "--json",
                "--save",
                str(tmp_path / "d.rrd"),
            ]
        )
        == 0
    )
    d = json.loads(capsys.readouterr().out)
    assert d["scored"] == n


@pytest.mark.slow
def test_more_humans_than_the_model_was_made_for_is_one_line(mixed, capsys):
    for cmd in (["eval", str(mixed["four"])], [str(mixed["four"])]):
        assert main([*cmd, "--model", str(mixed["models"][0])]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err
        assert "4 humans" in err and "at most 3" in err
