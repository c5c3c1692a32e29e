"""`--serve` stopped by SIGTERM, SIGINT or SIGHUP stops its rerun server and removes its
temporary folder; a second `--serve` refuses a port that another server holds instead of
reporting it. A real `mhri-replay` process and real rerun servers on 127.0.0.1."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import write_log

from mhri_replay.cli import main
from mhri_replay.viz.viewer import group_alive, port_free, start_web_viewer, stop_viewer


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _answers(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture(scope="module")
def small_log(tmp_path_factory) -> Path:
    return write_log(tmp_path_factory.mktemp("serve") / "s.mcap", seconds=3).path


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_a_signal_stops_the_server_and_removes_its_folder(tmp_path, small_log, sig):
    web, grpc = _free_port(), _free_port()
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    # torch keeps its compiler cache under TMPDIR (torch._dynamo, imported when the model's
    # parameters are counted on the meta device): a cache meant to stay, kept apart here.
    env = {**os.environ, "TMPDIR": str(tmpdir), "DISPLAY": "", "WAYLAND_DISPLAY": "",
           "TORCHINDUCTOR_CACHE_DIR": str(tmp_path / "torch-cache")}
    proc = subprocess.Popen([sys.executable, "-m", "mhri_replay", str(small_log), "--serve",
                             "--web-port", str(web), "--grpc-port", str(grpc)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    try:
        lines = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, proc.stderr.read()
            lines.append(line)
            if line.startswith("serving on"):
                break
        assert lines[-1].startswith(f"serving on http://127.0.0.1:{web}")
        assert _answers(web) and _answers(grpc)
        assert list(tmpdir.iterdir()), "the recording is served from a temporary folder"
        proc.send_signal(sig)
        rc = proc.wait(timeout=30)
        err = proc.stderr.read()
        assert "Traceback" not in err
        assert rc in (0, 128 + sig), (rc, err)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    time.sleep(0.3)
    assert not _answers(web) and not _answers(grpc), "the rerun server is still serving"
    assert port_free(web) and port_free(grpc)
    assert not list(tmpdir.iterdir()), "the temporary folder was left behind"


def test_a_second_serve_refuses_a_port_it_does_not_own(tmp_path, small_log, capsys):
    web, grpc = _free_port(), _free_port()
    stale = start_web_viewer(None, web, grpc)  # a server left running
    try:
        deadline = time.monotonic() + 60
        while not (_answers(web) and _answers(grpc)) and time.monotonic() < deadline:
            time.sleep(0.1)
        rc = main([str(small_log), "--serve", "--web-port", str(web), "--grpc-port", str(grpc)])
        out, err = capsys.readouterr()
        assert rc == 2 and "serving on" not in out
        assert err.startswith("error: --web-port: port") and "already in use" in err
        assert err.count("\n") == 1
        assert stale.poll() is None  # the other server is not touched
    finally:
        stop_viewer(stale)
    assert not group_alive(stale.pid), "stop_viewer left a process of the group"
