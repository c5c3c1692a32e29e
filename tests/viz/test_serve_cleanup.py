"""`--serve` stopped by SIGTERM, SIGINT or SIGHUP stops its rerun server and removes its
temporary folder, SIGINT even where the parent started it with SIGINT ignored; a second
`--serve` refuses a port that another server holds instead of reporting it. A real
`mhri-replay` process and real rerun servers on 127.0.0.1; every process a test starts is
killed at its end, whatever happened."""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import psutil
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


TAG = "MHRI_SERVE_TEST"  # in the environment of every process a test here starts


def _tagged(tag: str) -> list[psutil.Process]:
    found = []
    for proc in psutil.process_iter():
        with contextlib.suppress(psutil.Error):
            if proc.environ().get(TAG) == tag:
                found.append(proc)
    return found


@pytest.fixture
def tag():
    """A tag for the environment of the processes the test starts. At the test's end every
    process that carries it is killed: the command, the rerun server it started in a
    session of its own, and whatever either left behind after a failure, a time-out or a
    kill (an orphan keeps its environment when its parent is gone)."""
    tag = uuid.uuid4().hex
    yield tag
    left = _tagged(tag)
    for proc in left:
        with contextlib.suppress(psutil.Error):
            proc.kill()
    psutil.wait_procs(left, timeout=10)


def _serve(tmp_path: Path, log: Path, sig: signal.Signals, tag: str) -> tuple:
    """A real `mhri-replay LOG --serve` in a process (and session) of its own, with its
    own TMPDIR; (process, web port, grpc port, that TMPDIR). The one stopped by SIGINT
    starts with SIGINT ignored, as a shell's background job or a parent that ignores it
    leaves it (Python then does not make it KeyboardInterrupt itself)."""
    web, grpc = _free_port(), _free_port()
    tmpdir = tmp_path / f"tmp-{sig.name}"
    tmpdir.mkdir()
    # torch keeps its compiler cache under TMPDIR (torch._dynamo, imported when the model's
    # parameters are counted on the meta device): a cache meant to stay, kept apart here.
    env = {
        **os.environ,
        "TMPDIR": str(tmpdir),
        "DISPLAY": "",
        "WAYLAND_DISPLAY": "",
        "TORCHINDUCTOR_CACHE_DIR": str(tmp_path / f"torch-cache-{sig.name}"),
        TAG: tag,
    }
    argv = [
        sys.executable,
        "-m",
        "mhri_replay",
        str(log),
        "--serve",
        "--web-port",
        str(web),
        "--grpc-port",
        str(grpc),
    ]
    if sig == signal.SIGINT:
        argv = ["sh", "-c", 'trap "" INT; exec "$@"', "sh", *argv]
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )
    return proc, web, grpc, tmpdir


def _lines(proc: subprocess.Popen) -> queue.Queue:
    """The process's stdout lines as they come (None at its end), read by a thread so that
    waiting for one has a time-out."""
    lines: queue.Queue = queue.Queue()

    def read() -> None:
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=read, daemon=True).start()
    return lines


def _wait_serving(proc: subprocess.Popen, lines: queue.Queue, web: int, sig) -> None:
    deadline = time.monotonic() + 120
    while True:
        try:
            line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            pytest.fail(f"{sig.name}: no 'serving on' in 120 s")
        assert line is not None, (sig, proc.wait(timeout=10), proc.stderr.read())
        if line.startswith("serving on"):
            assert line.startswith(f"serving on http://127.0.0.1:{web}"), sig
            return


def test_a_signal_stops_the_server_and_removes_its_folder(tmp_path, small_log, tag):
    """SIGTERM, SIGINT and SIGHUP, each to a server of its own; the three start side by
    side (most of each one's time is starting Python, torch and the replay)."""
    sigs = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
    runs = {sig: _serve(tmp_path, small_log, sig, tag) for sig in sigs}
    for sig, (proc, web, grpc, tmpdir) in runs.items():
        _wait_serving(proc, _lines(proc), web, sig)
        assert _answers(web) and _answers(grpc), sig
        assert list(tmpdir.iterdir()), "the recording is served from a temporary folder"
        proc.send_signal(sig)
    for sig, (proc, *_) in runs.items():
        try:
            rc = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{sig.name}: the server kept running 30 s after the signal")
        err = proc.stderr.read()
        assert "Traceback" not in err, (sig, err)
        assert rc in (0, 128 + sig), (sig, rc, err)
    time.sleep(0.3)
    for sig, (_proc, web, grpc, tmpdir) in runs.items():
        assert not _answers(web) and not _answers(grpc), f"{sig.name}: the server still serves"
        assert port_free(web) and port_free(grpc), sig
        assert not list(tmpdir.iterdir()), f"{sig.name}: the temporary folder was left behind"
    assert not _tagged(tag), "a process of the servers was left behind"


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
