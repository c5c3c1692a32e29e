"""A screenshot of the Rerun web viewer on a recording, headless, for the docs.

    python -m mhri_replay.viz.screenshot replay.rrd docs/replay.png
    python -m mhri_replay.viz.screenshot replay.rrd shot.png --settle 240 --at 41.8

Starts the rerun CLI's web viewer on 127.0.0.1, has it load the recording from a
static file server on 127.0.0.1, opens it in the system's chromium through Playwright (``pip
install 'mhri-replay[screenshot]'``;
Playwright drives the installed browser, it downloads none), waits for the viewer
to compile its shaders on the software rasteriser (and, with ``--at``, puts the time
cursor there, paused), and saves a PNG.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import http.server
import shutil
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import quote

from mhri_replay.core.errors import InputError
from mhri_replay.viz.viewer import LOOPBACK, start_web_viewer, stop_viewer

CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def _wait_for_port(port: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex((LOOPBACK, port)) == 0:
                return
        time.sleep(0.2)
    raise InputError(
        f"the web viewer did not start on port {port}",
        "rerun --web-viewer",
        "check that the rerun command runs",
    )


def _serve_folder(folder: Path, port: int) -> http.server.ThreadingHTTPServer:
    """A static server of ``folder`` on 127.0.0.1 that the viewer's page may fetch from."""

    class Handler(http.server.SimpleHTTPRequestHandler):
        def end_headers(self) -> None:
            # The viewer page lives on another port: it fetches the file cross-origin.
            self.send_header("Access-Control-Allow-Origin", "*")
            super().end_headers()

        def log_message(self, *args) -> None:  # keep the command's output clean
            pass

    httpd = http.server.ThreadingHTTPServer(
        (LOOPBACK, port), functools.partial(Handler, directory=str(folder))
    )
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd


@contextlib.contextmanager
def viewer_page(rrd: str | Path, size: tuple[int, int] = (1400, 900)) -> Iterator[Any]:
    """A Playwright page of the web viewer loading ``rrd``, served on 127.0.0.1: the page
    has just been asked for (``page.goto`` returned) when the block starts.

    The page loads the file over HTTP from 127.0.0.1 (much faster than streaming it
    through the viewer's gRPC proxy on a software rasteriser).
    """
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise InputError(
            "playwright is not installed", "screenshot", "pip install 'mhri-replay[screenshot]'"
        ) from None
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise InputError(
            "no chromium browser found", "screenshot", "install one, e.g. apt-get install chromium"
        )
    rrd = Path(rrd).resolve()
    web_port, grpc_port, file_port = _free_port(), _free_port(), _free_port()
    httpd = _serve_folder(rrd.parent, file_port)
    server = start_web_viewer(None, web_port, grpc_port)
    try:
        _wait_for_port(web_port, 30.0)
        file_url = quote(f"http://{LOOPBACK}:{file_port}/{rrd.name}", safe="")
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page(viewport={"width": size[0], "height": size[1]})
                page.goto(f"http://{LOOPBACK}:{web_port}?url={file_url}")
                yield page
            finally:
                browser.close()
    finally:
        stop_viewer(server)
        httpd.shutdown()


# Where the time panel's controls sit in the page with the default blueprint (the time
# panel expanded at the bottom), as fractions of its width and height: the viewer draws
# on a canvas, so they are reached by position. Measured at 1400x900.
TIME_FIELD = (0.29, 0.848)  # the current time, editable
PLAY_BUTTON = (0.0193, 0.849)  # play / pause


def _time_pixels(page: Any, size: tuple[int, int]) -> bytes:
    x, y = TIME_FIELD[0] * size[0], TIME_FIELD[1] * size[1]
    return page.screenshot(clip={"x": x - 70, "y": y - 10, "width": 140, "height": 20})


def seek(page: Any, at: float | str, size: tuple[int, int]) -> None:
    """Put the time cursor at ``at`` on the timeline shown, paused: seconds (a float), or
    what to type as it is (a step of a sequence timeline: "2"); typed into the
    current-time field, then paused if the time still moves."""
    for _ in range(3):
        page.mouse.dblclick(TIME_FIELD[0] * size[0], TIME_FIELD[1] * size[1])
        page.keyboard.press("Control+A")
        page.keyboard.type(at if isinstance(at, str) else f"{at:g}s")
        page.keyboard.press("Enter")
        page.wait_for_timeout(1500)
        before = _time_pixels(page, size)
        page.wait_for_timeout(1500)
        if _time_pixels(page, size) == before:
            return  # paused there
        page.mouse.click(PLAY_BUTTON[0] * size[0], PLAY_BUTTON[1] * size[1])


def screenshot(
    rrd: str | Path,
    png: str | Path,
    size: tuple[int, int] = (1400, 900),
    settle_s: float = 60.0,
    at_s: float | str | None = None,
) -> Path:
    """Save a PNG of the web viewer showing ``rrd`` after ``settle_s`` (at ``at_s`` on the
    timeline shown, if given: ``seek``); returns its path."""
    png = Path(png)
    with viewer_page(rrd, size) as page:
        page.wait_for_timeout(settle_s * 1000)
        if at_s is not None:
            seek(page, at_s, size)
            page.wait_for_timeout(10_000)
        png.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(png))
    return png


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rrd", type=Path)
    ap.add_argument("png", type=Path)
    ap.add_argument("--width", type=int, default=1400)
    ap.add_argument("--height", type=int, default=900)
    ap.add_argument("--settle", type=float, default=60.0, help="seconds to let the viewer load")
    ap.add_argument(
        "--at",
        type=float,
        default=None,
        help="seconds on the session timeline to put the time cursor at",
    )
    args = ap.parse_args(argv)
    print(screenshot(args.rrd, args.png, (args.width, args.height), args.settle, args.at))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
