"""An installed wheel carries what the commands need: the model and the sample logs.

The wheel is built from a copy of the sources and installed into a folder outside the
checkout; ``mhri-replay diff`` without logs runs from there on the sample logs it ships.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from conftest import REPO, SAMPLE_LOGS

SOURCES = ("pyproject.toml", "README.md", "mhri_replay")


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("wheel")
    src = root / "src"
    src.mkdir()
    for name in SOURCES:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(REPO / name, src / name)
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(root / "dist"), str(src)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    wheel = next((root / "dist").glob("mhri_replay-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    logs = sorted(SAMPLE_LOGS.glob("*.mcap"))
    assert logs, f"no sample log in {SAMPLE_LOGS}"
    for log in logs:
        assert f"mhri_replay/sample_logs/{log.name}" in names
    assert "mhri_replay/models/default.pt" in names
    assert "mhri_replay/models/default.safetensors" in names
    site = root / "site"
    subprocess.run(
        [*pip, "install", "--no-deps", "--no-index", "--target", str(site), str(wheel)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    return site


def run_installed(site: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(site)}
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )


@pytest.mark.slow
def test_diff_without_logs_runs_from_an_installed_wheel(installed, tmp_path):
    where = run_installed(
        installed, tmp_path, "-c", "import mhri_replay.sample_logs as s; print(s.FOLDER)"
    )
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()) == (installed / "mhri_replay" / "sample_logs").resolve()
    model = installed / "mhri_replay" / "models" / "default.pt"
    r = run_installed(
        installed,
        tmp_path,
        "-m",
        "mhri_replay",
        "diff",
        "--model",
        str(model),
        "--model",
        str(model),
        "--json",
        "--save",
        str(tmp_path / "d.rrd"),
    )
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["scored"] > 0 and report["disagreements"] == 0
    assert (tmp_path / "d.rrd").stat().st_size > 0
    # the default model, from the wheel's weights-only file, replays without torch
    r = run_installed(
        installed,
        tmp_path,
        "-c",
        "import sys; from mhri_replay.cli import main; "
        "import mhri_replay.sample_logs as s; "
        "rc = main([str(s.FOLDER / 'task_01.mcap'), '--save', 'r.rrd']); "
        "print(rc, 'torch' in sys.modules)",
    )
    assert r.returncode == 0 and r.stdout.split()[-2:] == ["0", "False"], r.stderr
