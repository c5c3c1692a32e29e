"""The one output-path policy, command by command, through the real CLI: a target that is a
device (/dev/full), a folder or one of the inputs is refused with one line before any
work; a missing folder is created; a full disk (a file-size limit, as `ulimit -f` sets)
gives one line and leaves neither the target nor any temporary or partial file."""

from __future__ import annotations

import contextlib
import resource
import stat
from pathlib import Path

import pytest
from conftest import write_log

from mhri_replay.cli import main

PEOPLE = "id,role,name\nA,human,A\nB,human,B\nrobot,robot,R\n"


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("outputs")
    log = write_log(root / "s.mcap", seconds=3).path
    (root / "people.csv").write_text(PEOPLE)
    (root / "t.csv").write_text("start,end,speaker,text\n0,1,A,hello\n1.5,2.5,B,hi robot\n")
    return {"root": root, "log": log, "people": root / "people.csv", "t": root / "t.csv"}


def commands(w: dict[str, Path]) -> dict[str, callable]:
    """Command name -> argv for a given output path."""
    log = str(w["log"])
    return {
        "import": lambda out: [
            "record",
            "import",
            "-p",
            str(w["people"]),
            "--blank-video",
            "16x16@2",
            "-t",
            str(w["t"]),
            "--start",
            "0",
            "-o",
            str(out),
        ],
        "export csv": lambda out: ["record", "export", log, "--to", "csv", "-o", str(out)],
        "export eaf": lambda out: ["record", "export", log, "--to", "eaf", "-o", str(out)],
        "recover": lambda out: ["recover", log, "-o", str(out)],
        "synth": lambda out: [
            "record",
            "synth",
            "--sessions",
            "1",
            "--config",
            "request_blocks=1,1",
            "--config",
            "fps=2",
            "--out",
            str(out),
        ],
        "replay --save": lambda out: [log, "--save", str(out)],
        "replay --export": lambda out: [
            log,
            "--save",
            str(out.parent / "r.rrd"),
            "--export",
            str(out),
        ],
        "eval --json": lambda out: ["eval", log, "--json", str(out)],
        "eval --predictions": lambda out: ["eval", log, "--predictions", str(out)],
        "train --out": lambda out: [
            "train",
            log,
            "--out",
            str(out),
            "--epochs",
            "1",
            "--no-progress",
        ],
        "diff --save": lambda out: [
            "diff",
            "--model",
            "a.pt",
            "--model",
            "b.pt",
            log,
            "--save",
            str(out),
        ],
    }


SUFFIX = {
    "import": ".mcap",
    "export csv": ".csv",
    "export eaf": ".eaf",
    "recover": ".mcap",
    "synth": "",
    "replay --save": ".rrd",
    "replay --export": ".csv",
    "eval --json": ".json",
    "eval --predictions": ".csv",
    "train --out": ".pt",
    "diff --save": ".rrd",
}


def run(capsys, argv) -> tuple[int, str]:
    """(exit code, the error line); a progress bar before it is on a line of its own."""
    rc = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.startswith("error: ")]
    assert len(lines) <= 1, err
    return rc, (lines[0] + "\n") if lines else err


@pytest.mark.parametrize("name", sorted(SUFFIX))
def test_a_device_or_a_folder_is_refused_before_any_work(world, capsys, name, tmp_path):
    make = commands(world)[name]
    if name != "synth":  # synth writes into a folder: a device cannot be one
        device = tmp_path / f"full{SUFFIX[name]}"
        device.symlink_to("/dev/full")  # with the suffix the command asks for
        for target in (Path("/dev/full"), device):
            rc, err = run(capsys, make(target))
            assert rc == 2 and err.count("\n") == 1, err
        assert "not a regular file" in err
        assert stat.S_ISCHR(Path("/dev/full").stat().st_mode) and device.is_symlink()
        folder = tmp_path / f"folder{SUFFIX[name]}"
        folder.mkdir()
        rc, err = run(capsys, make(folder))
        assert rc == 2 and "is a folder" in err and list(folder.iterdir()) == []
    else:
        file = tmp_path / "a_file"
        file.write_text("x")
        rc, err = run(capsys, make(file))
        assert rc == 2 and "is a file, not a folder" in err and file.read_text() == "x"


@pytest.mark.parametrize("name", ["export csv", "recover", "eval --json", "replay --export"])
def test_an_input_as_the_output_is_refused(world, capsys, name):
    before = world["log"].read_bytes()
    rc, err = run(capsys, commands(world)[name](world["log"]))
    assert rc == 2 and ("also an input" in err or "cannot export" in err), err
    assert world["log"].read_bytes() == before


@pytest.mark.parametrize("name", ["import", "export eaf", "recover", "eval --predictions"])
def test_a_missing_folder_is_created(world, capsys, name, tmp_path):
    out = tmp_path / "new" / "deeper" / f"out{SUFFIX[name]}"
    rc, err = run(capsys, commands(world)[name](out))
    assert rc == 0 and out.is_file(), err


@contextlib.contextmanager
def file_size_limit(nbytes: int):
    """What `ulimit -f` does, for this process (Python ignores SIGXFSZ, so a write past
    the limit fails with EFBIG)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


@pytest.mark.parametrize(
    "name", ["import", "export eaf", "recover", "synth", "replay --save", "eval --predictions"]
)
def test_a_full_disk_is_one_line_and_leaves_nothing(world, capsys, name, tmp_path, monkeypatch):
    monkeypatch.setenv("MHRI_CACHE", str(tmp_path / "cache"))  # the cache is skipped, too
    out = tmp_path / "out" / f"target{SUFFIX[name]}"
    limit = 16384 if name in ("synth", "replay --save") else 1024
    with file_size_limit(limit):
        rc, err = run(capsys, commands(world)[name](out))
    assert rc == 2 and err.count("\n") == 1 and "no space left" in err, err
    left = [p.name for p in (tmp_path / "out").rglob("*") if p.is_file() and p.name != "r.rrd"]
    assert left == [], f"left behind: {left}"
