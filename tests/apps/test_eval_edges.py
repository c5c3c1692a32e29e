"""What a new user met in eval, diff, failures and train (issue 37's rough edges): a
mistyped --by key, a table's times shown as if measured, slice names, "rows", a pool
started for three logs, a CSV given as a model, the help's wording, bars in a pipe."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pytest

from mhri_replay.cli import main
from mhri_replay.sample_logs import FOLDER as SAMPLE_LOGS

SAMPLES = sorted(Path(SAMPLE_LOGS).glob("*.mcap"))


def one_line_error(capsys, args: list[str]) -> str:
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


@pytest.mark.parametrize(
    "command",
    [
        ["diff", "--model", "default", "--model", "rule:text"],
        ["eval", str(SAMPLE_LOGS), "--model", "rule:text"],
        ["eval", str(SAMPLE_LOGS), "--workers", "0"],  # the corpus runner's path
        ["failures", str(SAMPLE_LOGS), "--model", "rule:text"],
    ],
    ids=["diff", "eval", "eval-runner", "failures"],
)
def test_a_slice_key_no_log_has_is_refused_with_the_keys_there_are(capsys, tmp_path, command):
    save = ["--save", str(tmp_path / "d.rrd")] if command[0] == "diff" else []
    err = one_line_error(capsys, [*command, *save, "--by", "speaker_name"])
    assert "--by" in err and "'speaker_name'" in err
    assert "source" in err and "gaze_category" in err  # a key the logs have, the built-ins
    assert not (tmp_path / "d.rrd").exists()
    # a key the logs have is a slice
    assert main([*command, *save, "--by", "source"]) == 0
    assert "slices by source" in capsys.readouterr().out


@pytest.fixture(scope="module")
def rule_rows(tmp_path_factory):
    """A result table written by eval (the text rule: no training, no network)."""
    tmp = tmp_path_factory.mktemp("edges")
    rows = tmp / "rule.csv"
    assert main(["eval", str(SAMPLE_LOGS), "--model", "rule:text", "--predictions", str(rows)]) == 0
    return rows


def test_a_tables_times_are_marked_as_the_files_not_this_runs(rule_rows, capsys, tmp_path):
    capsys.readouterr()
    out = tmp_path / "t.json"
    assert (
        main(["eval", str(SAMPLE_LOGS), "--model", f"predictions:{rule_rows}", "--json", str(out)])
        == 0
    )
    text = capsys.readouterr().out
    name = f"predictions:{rule_rows.stem}"
    rows = [line for line in text.splitlines() if line.startswith(name)]
    timed = [line for line in rows if "*" in line]
    assert timed and all(re.search(r"\d\.\d\d\*", line) for line in timed)
    assert f"* the times of {name} are those written in {rule_rows}" in text
    assert "not measured in this run" in text
    row = json.loads(out.read_text())["methods"][name]
    assert row["times from"] == str(rule_rows)
    # a method run here has no mark
    assert main(["eval", str(SAMPLE_LOGS), "--model", "rule:text"]) == 0
    assert "*" not in capsys.readouterr().out


def test_slices_name_the_gaze_categories_as_every_other_table(rule_rows, capsys, tmp_path):
    out = tmp_path / "s.json"
    assert (
        main(
            [
                "eval",
                str(SAMPLE_LOGS),
                "--model",
                "rule:text",
                "--by",
                "gaze_category",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    values = {s["gaze_category"] for s in json.loads(out.read_text())["slices"]}
    assert values == {"Consistency", "Look w/o Speak", "Speak w/o Look"}
    assert "Look w/o Speak" in text and "look_without_speak" not in text
    assert "(none)" not in text  # no slice of unscored rows (the robot's turns)


def test_eval_says_what_a_row_is_and_runs_a_small_corpus_here(capsys, monkeypatch):
    """Three logs on a machine of four CPUs: no pool (its start would cost more than the
    logs); the report line says what its rows are."""
    monkeypatch.setattr(os, "cpu_count", lambda: 4)
    assert main(["eval", str(SAMPLE_LOGS), "--no-progress"]) == 0
    err = capsys.readouterr().err
    line = next(x for x in err.splitlines() if " sessions, " in x)
    assert "on this process" in line, line
    assert re.search(r"\d+ result rows \(one an utterance and method", line), line


def test_a_csv_given_as_a_model_suggests_predictions(rule_rows, capsys):
    err = one_line_error(capsys, ["eval", str(SAMPLE_LOGS), "--model", str(rule_rows)])
    assert f"--model predictions:{rule_rows}" in err


def test_the_help_says_two_or_more_methods_and_counts_in_the_singular(capsys):
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    diff = next(x for x in text.splitlines() if x.strip().startswith("diff"))
    assert "two or more methods" in diff, diff
    listed = next(x for x in text.splitlines() if x.strip().startswith("eval"))
    assert "one or more methods" in listed, listed
    err = one_line_error(capsys, ["diff", "--model", "default"])
    assert "1 method given" in err
    assert main(["eval", str(SAMPLES[0]), "--model", "rule:text"]) == 0
    assert "rule:text on 1 log\n" in capsys.readouterr().out


@pytest.mark.slow
def test_train_draws_no_bars_into_a_pipe(capsys, tmp_path):
    """--progress is the default; stderr here is no terminal: no tqdm bars in it."""
    assert (
        main(
            [
                "train",
                str(SAMPLE_LOGS),
                "--epochs",
                "1",
                "--threads",
                "1",
                "--out",
                str(tmp_path / "m.pt"),
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert "\r" not in err and "epoch" not in err, err[:300]
