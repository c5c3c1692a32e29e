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

pytestmark = pytest.mark.slow  # web-viewer servers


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


def _serve(tmp_path: Path, log: Path, sig: signal.Signals) -> tuple:
    """A real `mhri-replay LOG --serve` in a process (and session) of its own, with its
    own TMPDIR; (process, web port, grpc port, that TMPDIR)."""
    web, grpc = _free_port(), _free_port()
    tmpdir = tmp_path / f"tmp-{sig.name}"
    tmpdir.mkdir()
    # torch keeps its compiler cache under TMPDIR (torch._dynamo, imported when the model's
    # parameters are counted on the meta device): a cache meant to stay, kept apart here.
    env = {**os.environ, "TMPDIR": str(tmpdir), "DISPLAY": "", "WAYLAND_DISPLAY": "",
           "TORCHINDUCTOR_CACHE_DIR": str(tmp_path / f"torch-cache-{sig.name}")}
    proc = subprocess.Popen([sys.executable, "-m", "mhri_replay", str(log), "--serve",
                             "--web-port", str(web), "--grpc-port", str(grpc)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    return proc, web, grpc, tmpdir


def test_a_signal_stops_the_server_and_removes_its_folder(tmp_path, small_log):
    """SIGTERM, SIGINT and SIGHUP, each to a server of its own; the three start side by
    side (most of each one's time is starting Python, torch and the replay)."""
    sigs = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
    runs = {sig: _serve(tmp_path, small_log, sig) for sig in sigs}
    try:
        for sig, (proc, web, grpc, tmpdir) in runs.items():
            lines = []
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                line = proc.stdout.readline()
                assert line or proc.poll() is None, (sig, proc.stderr.read())
                lines.append(line)
                if line.startswith("serving on"):
                    break
            assert lines[-1].startswith(f"serving on http://127.0.0.1:{web}"), sig
            assert _answers(web) and _answers(grpc), sig
            assert list(tmpdir.iterdir()), "the recording is served from a temporary folder"
            proc.send_signal(sig)
        for sig, (proc, *_) in runs.items():
            rc = proc.wait(timeout=30)
            err = proc.stderr.read()
            assert "Traceback" not in err, (sig, err)
            assert rc in (0, 128 + sig), (sig, rc, err)
    finally:
        for proc, *_ in runs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    time.sleep(0.3)
    for sig, (_proc, web, grpc, tmpdir) in runs.items():
        assert not _answers(web) and not _answers(grpc), f"{sig.name}: the server still serves"
        assert port_free(web) and port_free(grpc), sig
        assert not list(tmpdir.iterdir()), f"{sig.name}: the temporary folder was left behind"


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
