"""Where a recording goes: a file, the native viewer, or the web viewer on 127.0.0.1.

rerun-sdk's own serving functions bind 0.0.0.0; the web viewer here is the CLI that
comes with rerun-sdk, started with ``--bind 127.0.0.1`` on a saved file, so nothing
is served beyond this machine.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

from mhri_replay.core.errors import InputError

WEB_VIEWER_PORT = 9090
GRPC_PORT = 9876
LOOPBACK = "127.0.0.1"


def rerun_cli() -> str:
    """The ``rerun`` executable that comes with rerun-sdk (next to this Python first)."""
    here = Path(sys.executable).parent / "rerun"
    found = str(here) if here.exists() else shutil.which("rerun")
    if found is None:
        raise InputError(
            "the rerun command is not installed",
            "rerun-sdk",
            "pip install rerun-sdk==0.41.0 (it installs the rerun command)",
        )
    return found


def has_display() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def merge(parts: Sequence[Path], out: Path) -> Path:
    """Merge single-recording .rrd files into one file that keeps each recording."""
    if len(parts) == 1:
        shutil.move(parts[0], out)
        return out
    proc = subprocess.run(
        [rerun_cli(), "rrd", "merge", *map(str, parts), "-o", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        # A full disk or a file-size limit is the usual cause; the caller's output policy
        # turns OSError into its one line and removes what was written.
        raise OSError(
            errno.ENOSPC if "space" in last.lower() or "too large" in last.lower() else errno.EIO,
            f"rerun rrd merge failed: {last}",
            str(out),
        )
    return out


def web_url(web_port: int = WEB_VIEWER_PORT, grpc_port: int = GRPC_PORT) -> str:
    return f"http://{LOOPBACK}:{web_port}?url=rerun%2Bhttp%3A%2F%2F{LOOPBACK}%3A{grpc_port}%2Fproxy"


def start_web_viewer(
    rrd: Path | None, web_port: int = WEB_VIEWER_PORT, grpc_port: int = GRPC_PORT
) -> subprocess.Popen:
    """Serve ``rrd`` (or nothing yet) to the web viewer on 127.0.0.1; stop it with
    ``stop_viewer``. The ``rerun`` command may be a Python launcher whose child is the
    real server, so it gets a process group of its own, stopped as a whole."""
    args = [
        rerun_cli(),
        "--web-viewer",
        "--bind",
        LOOPBACK,
        "--web-viewer-port",
        str(web_port),
        "--port",
        str(grpc_port),
    ] + ([str(rrd)] if rrd else [])
    return subprocess.Popen(
        args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )


def group_alive(pgid: int) -> bool:
    """Is any process of the group left (one we may not signal counts as alive)?"""
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


def stop_viewer(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """Stop a viewer started by ``start_web_viewer`` and every process it started: its
    process group, asked to terminate, then killed if anything of it is left."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        deadline = time.monotonic() + timeout_s
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=timeout_s)
        while group_alive(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        if proc.poll() is not None and not group_alive(proc.pid):
            return


def port_free(port: int) -> bool:
    """Can this process listen on 127.0.0.1:``port``? (A port in TIME_WAIT counts as free,
    as it does for the viewer.)"""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((LOOPBACK, port))
        except OSError:
            return False
    return True


def _answers(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex((LOOPBACK, port)) == 0


def check_ports(web_port: int, grpc_port: int) -> None:
    """Refuse ports that another process holds (a viewer left running, say)."""
    for port, option in ((web_port, "--web-port"), (grpc_port, "--grpc-port")):
        if not port_free(port):
            raise InputError(
                f"port {port} on {LOOPBACK} is already in use (another viewer still running?)",
                option,
                f"stop what holds it, or give {option} with a free port",
            )


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """While serving, Ctrl-C (SIGINT) raises KeyboardInterrupt even where this process was
    started with SIGINT ignored (a job a shell started in the background, or any parent
    that ignores it: Python then leaves it ignored), and so do SIGTERM and SIGHUP where
    the caller set no handler of its own (the command line sets its own). Once: a second
    signal during the cleanup does not cut it short. The handlers before are put back
    afterwards. Only the main thread can set handlers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    raised = False

    def stop(signum: int, _frame) -> None:
        nonlocal raised
        if not raised:
            raised = True
            raise KeyboardInterrupt(signal.Signals(signum).name)

    sigs = [signal.SIGINT] + [
        sig for sig in (signal.SIGTERM, signal.SIGHUP) if not callable(signal.getsignal(sig))
    ]
    previous = {sig: signal.signal(sig, stop) for sig in sigs}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def serve_until_interrupted(
    rrd: Path,
    echo,
    web_port: int = WEB_VIEWER_PORT,
    grpc_port: int = GRPC_PORT,
    start_timeout_s: float = 60.0,
) -> None:
    """Serve ``rrd`` until Ctrl-C, SIGTERM or SIGHUP (each raises KeyboardInterrupt here,
    whatever the parent left them as: ``interruptible``), then stop the server and every
    process it started.

    "serving on" is printed only once the server this call started answers on both
    ports: a port that another process holds (a viewer left running, say) is refused
    before starting, and a server that exits at start is reported with its last line."""
    check_ports(web_port, grpc_port)
    with interruptible():
        _serve(rrd, echo, web_port, grpc_port, start_timeout_s)


def _serve(rrd: Path, echo, web_port: int, grpc_port: int, start_timeout_s: float) -> None:
    proc = start_web_viewer(rrd, web_port, grpc_port)
    try:
        deadline = time.monotonic() + start_timeout_s
        while not (_answers(web_port) and _answers(grpc_port)):
            if proc.poll() is not None:
                last = (
                    (
                        proc.stderr.read().decode(errors="replace").strip().splitlines()
                        or ["no output"]
                    )[-1]
                    if proc.stderr
                    else "no output"
                )
                raise InputError(
                    f"the rerun web viewer exited at start: {last}",
                    "--serve",
                    "check that the ports are free (--web-port, --grpc-port)",
                )
            if time.monotonic() > deadline:
                raise InputError(
                    f"the rerun web viewer did not answer in {start_timeout_s:.0f} s",
                    "--serve",
                    "try again; check `rerun --version`",
                )
            time.sleep(0.1)
        echo(f"serving on {web_url(web_port, grpc_port)} (Ctrl-C stops)")
        proc.wait()
    except KeyboardInterrupt:
        echo("stopped serving")
    finally:
        stop_viewer(proc)


def open_native(rrd: Path) -> None:
    """Open ``rrd`` in the native viewer, detached, so the command returns."""
    subprocess.Popen(
        [rerun_cli(), str(rrd)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
