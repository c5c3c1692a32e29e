"""Terminal sanitising: names, texts and paths that come from a file reach the terminal
escaped (no escape sequence, carriage return, newline or bidirectional override acts on
it) and cut to a readable length, in `info` and in every error line; and the commands'
own option errors (train --threads 0, --lr nan) are one line too."""

from __future__ import annotations

import json

import pytest
from conftest import T0_NS
from hostile import jpeg
from hypothesis import given, settings
from hypothesis import strategies as st

from mhri_replay.cli import main
from mhri_replay.core.errors import LogError, printable
from mhri_replay.logs.format import Camera, Participant, SessionInfo, Utterance
from mhri_replay.logs.writer import SessionWriter

EVIL = [
    "\x1b[2J\x1b[31mred",
    "two\nlines",
    "\rback",
    "\u202eevil",
    "\x07bell",
    "\x9b31m",
    "tab\there",
]


def acts_on_a_terminal(text: str) -> bool:
    """Any character a terminal would act on, other than the newline that ends a line."""
    return any(not c.isprintable() and c != "\n" for c in text)


def evil_log(path, name: str):
    people = (
        Participant("A", "human", name),
        Participant("B", "human", "B" * 250),
        Participant("robot", "robot", "R"),
    )
    cams = tuple(
        Camera(n, t, 32, 24, 10.0, name)
        for n, t in (
            ("scene", "/camera/scene/compressed"),
            ("robot_eye", "/camera/robot_eye/compressed"),
        )
    )
    info = SessionInfo(name, "task", people, cams, extra={"note": name})
    with SessionWriter(path, info) as w:
        for i in range(10):
            w.write_image("scene", T0_NS + i * 100_000_000, jpeg(32, 24))
            w.write_image("robot_eye", T0_NS + i * 100_000_000, jpeg(32, 24))
        w.write_utterance(Utterance(name[:30] or "u", T0_NS, T0_NS + 10, "A", name))
    return path


@pytest.mark.parametrize("name", EVIL)
def test_info_prints_names_from_the_file_escaped(tmp_path, capsys, name):
    rc = main(["info", str(evil_log(tmp_path / "e.mcap", name))])
    out = capsys.readouterr().out
    assert rc == 0 and not acts_on_a_terminal(out)
    assert printable(name) in out  # shown, escaped, not dropped
    assert max(len(line) for line in out.splitlines()) <= 1100


def test_an_error_line_quoting_the_file_is_escaped_and_short(tmp_path, capsys):
    people = tmp_path / "p.json"
    people.write_text(json.dumps([{"id": "A\x1b[31m", "role": "human"}]))
    (tmp_path / "t.csv").write_text("start,end,speaker,text\n0,1,\x1b[2Jx" + "y" * 5000 + ",hi\n")
    rc = main(
        [
            "record",
            "import",
            "-p",
            str(people),
            "--blank-video",
            "16x16@1",
            "-t",
            str(tmp_path / "t.csv"),
            "-o",
            str(tmp_path / "o.mcap"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and not acts_on_a_terminal(err) and "\\x1b" in err
    assert max(len(line) for line in err.splitlines()) < 1000


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(what=st.text(), where=st.text(), hint=st.text())
def test_every_error_is_one_printable_line(what, where, hint):
    line = str(LogError(what, where or None, hint or None))
    assert "\n" not in line and not acts_on_a_terminal(line)


@pytest.mark.parametrize(
    "option",
    [["--threads", "0"], ["--lr", "nan"], ["--lr", "inf"], ["--epochs", "0"], ["--dropout", "nan"]],
)
def test_train_options_out_of_range_are_one_line(tmp_path, capsys, option):
    evil_log(tmp_path / "e.mcap", "A")
    rc = main(["train", str(tmp_path), "--out", str(tmp_path / "m.pt"), *option])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and err.count("\n") == 1, err
    assert f"{option[0][2:]}={option[1]}" in err or option[0] in err, err
    assert not (tmp_path / "m.pt").exists()
