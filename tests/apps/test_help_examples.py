"""Every `--help` is plain click text, and its examples run as written.

The examples are read from the help of every command and subcommand. Each one whose
input files exist from the repository root (the sample logs, the bundled model, the
real files of tests/data/real) runs here, in a scratch folder that holds copies of
the sample logs, and must exit 0; the others need files of the user's (a video, a
participant list, a corpus), a device, a server or minutes of work, and are listed
with what they need."""

from __future__ import annotations

import re
import shlex
import shutil

import click
import pytest
from conftest import REPO

from mhri_replay.cli import cli, main

# Options whose value is a file the command writes (not an input that must exist).
OUTPUT_OPTIONS = {"-o", "--out", "--save", "--export", "--json", "--predictions"}
# What keeps an example from running in a test, though its inputs exist.
NOT_HERE = {
    "--serve": "serves until Ctrl-C",
    "--llm": "the offline LLM or a server",
    "--ray": "a Ray cluster",
    "llm-server": "serves until Ctrl-C",
    "record capture": "cameras, or a minute of synthetic ones",
    "mhri-replay train": "minutes of training",
    "--sessions 60": "minutes of simulation",
    "--sessions 120": "minutes of simulation",
    "--samples": "rewrites the sample logs (minutes)",
}
_PATHLIKE = re.compile(r"[\w.*~-]*/|.*\.\w{2,8}$")


def _commands(cmd: click.Command, path: tuple[str, ...], ctx: click.Context):
    yield path, cmd, ctx
    if isinstance(cmd, click.Group):
        for name in cmd.list_commands(ctx):
            sub = cmd.get_command(ctx, name)
            yield from _commands(sub, (*path, name), click.Context(sub, info_name=name, parent=ctx))


def helps() -> dict[str, str]:
    """Command -> its --help text, as click prints it."""
    root = click.Context(cli, info_name="mhri-replay")
    return {
        " ".join(("mhri-replay", *path)): cmd.get_help(ctx)
        for path, cmd, ctx in _commands(cli, (), root)
    }


def examples(text: str) -> list[str]:
    """The command lines of a help text: lines that start with `mhri-replay`, with their
    `\\` continuations, less a description after two or more spaces."""
    out, lines = [], text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        if line.startswith("mhri-replay "):
            while line.endswith("\\") and i + 1 < len(lines):
                i += 1
                line = line[:-1].rstrip() + " " + lines[i].strip()
            out.append(re.split(r"\s{2,}", line)[0])
        i += 1
    return out


ALL = sorted({ex for text in helps().values() for ex in examples(text)})


def inputs(argv: list[str]) -> list[str]:
    """The arguments that name input files or folders."""
    out = []
    for prev, arg in zip(["", *argv], argv, strict=False):
        if arg.startswith("-") or prev in OUTPUT_OPTIONS or prev == ">":
            continue
        if arg.startswith("predictions:"):  # --model predictions:FILE reads FILE
            out.append(arg.split(":", 1)[1].split("#")[0])
            continue
        if ":" not in arg and "=" not in arg and _PATHLIKE.fullmatch(arg):
            out.append(arg)
    return out


def why_not(example: str, root) -> str | None:
    for marker, why in NOT_HERE.items():
        if re.search(rf"(^|\s){re.escape(marker)}(\s|=|$)", example):
            return why
    missing = [a for a in inputs(shlex.split(example)[1:]) if not (root / a).exists()]
    return f"files of the user's: {', '.join(missing)}" if missing else None


def test_help_is_plain_click_text():
    for name, text in helps().items():
        assert "``" not in text, f"{name} --help has raw RST: {text[:300]}"
        for ex in examples(text):
            assert ex.count("mhri-replay ") == 1, f"{name}: two examples run together: {ex}"


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    """A working folder like the repository root: mhri_replay/ with copies of the sample
    logs and the bundled models (commands write beside them: `fold`'s example writes
    mhri_replay/models/default.safetensors, which must never reach the checkout's) and
    links to the rest of the package (worker processes import it from here, as from a
    checkout), and the real test files."""
    root = tmp_path_factory.mktemp("examples")
    pkg = root / "mhri_replay"
    pkg.mkdir()
    for entry in (REPO / "mhri_replay").iterdir():
        if entry.name in ("sample_logs", "models"):
            shutil.copytree(
                entry, pkg / entry.name, ignore=shutil.ignore_patterns("*.rrd", "__pycache__")
            )
        elif entry.name != "__pycache__":
            (pkg / entry.name).symlink_to(entry)
    (root / "tests").mkdir()
    (root / "tests" / "data").symlink_to(REPO / "tests" / "data")
    return root


RUNNABLE = [ex for ex in ALL if why_not(ex, REPO) is None]


def test_enough_examples_run_here():
    assert len(RUNNABLE) >= 10, RUNNABLE
    for ex in ALL:
        why = why_not(ex, REPO)
        # Nothing bundled is missed: an example is left out only for what the package
        # cannot hold (the user's files, a device, a server, minutes of work).
        assert why is None or ("sample_logs" not in why and "models/" not in why), (ex, why)


@pytest.mark.slow
@pytest.mark.parametrize("example", RUNNABLE)
def test_example_runs_as_written(example, scratch, monkeypatch, capsys):
    monkeypatch.chdir(scratch)
    monkeypatch.delenv("DISPLAY", raising=False)  # never a viewer window
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("MHRI_CACHE", str(scratch / "cache"))
    argv = shlex.split(example)[1:]
    target = None
    if ">" in argv:
        argv, target = argv[: argv.index(">")], argv[argv.index(">") + 1]
    code = main(argv)
    out = capsys.readouterr()
    assert code == 0, f"{example}\n{out.out[-2000:]}\n{out.err[-2000:]}"
    if target:
        (scratch / target).write_text(out.out)


@pytest.mark.slow
def test_diff_help_says_how_to_get_a_second_model_and_runs(scratch, monkeypatch, capsys):
    """diff's first examples, in order: train a second model, then compare it with the
    bundled one, both as written."""
    monkeypatch.chdir(scratch)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("MHRI_CACHE", str(scratch / "cache"))
    train, diff = examples(helps()["mhri-replay diff"])[:2]
    assert train.startswith("mhri-replay train ") and "--out b.pt" in train
    assert diff == "mhri-replay diff --model default --model b.pt"
    for example in (train, diff):
        code = main(shlex.split(example)[1:])
        out = capsys.readouterr()
        assert code == 0, f"{example}\n{out.out[-2000:]}\n{out.err[-2000:]}"
    assert "McNemar" in out.out
