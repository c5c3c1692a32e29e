"""The web viewer is served on 127.0.0.1 only, and stopping it stops every process."""

from __future__ import annotations

import socket
import time

import pytest
from readback import listening as _listening

from mhri_replay.viz.viewer import start_web_viewer, stop_viewer

pytestmark = pytest.mark.slow  # a web-viewer server


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_web_viewer_binds_loopback_only_and_stops():
    web, grpc = _free_port(), _free_port()
    proc = start_web_viewer(None, web, grpc)
    try:
        deadline = time.monotonic() + 60
        while not (_listening(web) and _listening(grpc)) and time.monotonic() < deadline:
            assert proc.poll() is None, "the rerun web viewer exited at start"
            time.sleep(0.2)
        for port in (web, grpc):
            addrs = _listening(port)
            assert addrs, f"nothing listens on {port}"
            assert set(addrs) == {"0100007F"}, f"port {port} listens beyond 127.0.0.1: {addrs}"
    finally:
        stop_viewer(proc)
    time.sleep(0.5)
    assert not _listening(web) and not _listening(grpc)
