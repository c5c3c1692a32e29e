"""The output-path policy: refuse non-regular targets and inputs, create folders, write
atomically, leave nothing behind on failure (a full disk, a file-size limit)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mhri_replay.core.errors import OutputError
from mhri_replay.core.outputs import atomic_open, atomic_path, check_output, write_text


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".tmp" in p.name)


def test_writes_atomically_and_creates_the_folder(tmp_path):
    target = tmp_path / "a" / "b" / "out.txt"
    write_text(target, "hello")
    assert target.read_text() == "hello"
    write_text(target, "again")  # replaces a regular file
    assert target.read_text() == "again"
    assert leftovers(target.parent) == []


def test_failure_keeps_the_old_file_and_removes_the_temporary(tmp_path):
    target = tmp_path / "out.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_open(target, "wb") as f:
        f.write(b"half")
        raise RuntimeError("writer failed")
    assert target.read_bytes() == b"old"
    assert leftovers(tmp_path) == []


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full here")
def test_a_device_is_refused_and_left_alone():
    with pytest.raises(OutputError, match="not a regular file"):
        check_output("/dev/full")
    assert Path("/dev/full").is_char_device()


def test_a_folder_is_refused(tmp_path):
    with pytest.raises(OutputError, match="is a folder"), atomic_path(tmp_path):
        pass


def test_an_input_is_refused_also_through_a_link(tmp_path):
    src = tmp_path / "in.mcap"
    src.write_bytes(b"data")
    link = tmp_path / "link.mcap"
    link.symlink_to(src)
    for target in (src, link, tmp_path / "." / "in.mcap"):
        with pytest.raises(OutputError, match="also an input"):
            check_output(target, inputs=[src])
    assert src.read_bytes() == b"data"


def test_a_parent_that_is_a_file_gives_one_line(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="cannot create the folder"):
        check_output(tmp_path / "file" / "out.txt")


def test_a_file_size_limit_gives_one_line_and_no_partial_file(tmp_path):
    # ulimit -f in a child: Python ignores SIGXFSZ, so the write fails with EFBIG.
    code = (
        "import resource, sys\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))\n"
        "from mhri_replay.core.outputs import write_bytes\n"
        "from mhri_replay.core.errors import OutputError\n"
        "try:\n"
        f"    write_bytes({str(tmp_path / 'big.bin')!r}, b'x' * 100000)\n"
        "except OutputError as e:\n"
        "    print(e); sys.exit(2)\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ}, timeout=60
    )
    assert r.returncode == 2, r.stderr
    assert "no space left" in r.stdout and len(r.stdout.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []
