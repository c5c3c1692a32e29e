"""The layers as contracts (pyproject.toml, [tool.importlinter]): a module imports only
its own layer or those below it, and no command imports another. import-linter reads
the real import graph of the package, in-function imports included."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import REPO


def test_import_contracts_hold():
    pytest.importorskip("importlinter", reason="the dev extra's import-linter is not installed")
    run = subprocess.run([sys.executable, "-c", "from importlinter.cli import lint_imports_command;"
                          "lint_imports_command()"], cwd=REPO, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    assert "0 broken" in run.stdout


def test_a_broken_layer_is_caught(tmp_path):
    """The contract can fail: a copy of the package where the log layer imports the
    model layer breaks it."""
    pytest.importorskip("importlinter", reason="the dev extra's import-linter is not installed")
    import shutil

    pkg = tmp_path / "mhri_replay"
    shutil.copytree(REPO / "mhri_replay", pkg, ignore=shutil.ignore_patterns(
        "*.mcap", "*.pt", "__pycache__"))
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    with open(pkg / "logs" / "chunks.py", "a") as f:
        f.write("\nfrom mhri_replay.model import network  # noqa: E402,F401\n")
    run = subprocess.run([sys.executable, "-c", "import sys; sys.path.insert(0, '.');"
                          "from importlinter.cli import lint_imports_command;"
                          "lint_imports_command()"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode != 0
    assert "mhri_replay.logs.chunks -> mhri_replay.model.network" in run.stdout
