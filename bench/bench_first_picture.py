"""Time to the first picture: the replay command as a user runs it, recording sizes, the web viewer.

    python bench/bench_first_picture.py                    # command time and sizes
    python bench/bench_first_picture.py --parts 1,2,3      # and the web viewer's first frame
    python bench/bench_first_picture.py --repeat 5 --capture-s 30
    git archive restructure | tar -x -C /tmp/before   # a previous version, beside this one:
    python bench/bench_first_picture.py --parts 1 --baseline /tmp/before

Three parts, each with its baselines measured in the same run:

1. The whole ``mhri-replay mhri_replay/sample_logs/task_01.mcap --save x.rrd``, a
   fresh process as a user starts it (imports, model, t-SNE, encoding, writing),
   beside ``python -c pass`` and a bare iteration of every message of the same file
   with the mcap library, each run --repeat times in turn; median and best wall time.
   Target: at most 3 s.
2. The .rrd against its log, with the cameras as video (the default) and as the
   log's JPEG frames (``--cameras jpeg``), for a capture (``record capture`` of two
   synthetic 640x480 cameras at 30 fps, --capture-s seconds) and for imported real
   video (``record import --scene V --eye V`` of
   tests/data/real/faces/two_people_head_pose.gif). Target: at most 0.5x the log.
3. (--parts 3) The web viewer on the capture's recordings, in the system chromium
   through Playwright: seconds from asking for the page until a camera frame shows
   (the synthetic pattern's yellow bar is on screen), video against JPEG, beside a
   recording of one frame alone (the viewer's own start on a software rasteriser),
   timed once with a cold browser and once warm.
   Target: at most 10 s. The last screenshot of each is saved in --out.

The machine is shared: the load average is printed before and after.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "mhri_replay" / "sample_logs" / "task_01.mcap"
GIF = REPO / "tests" / "data" / "real" / "faces" / "two_people_head_pose.gif"
TARGET_S, TARGET_RATIO, TARGET_VIEWER_S = 3.0, 0.5, 10.0
BARE = ("import sys; from mcap.reader import make_reader\n"
        "with open(sys.argv[1], 'rb') as f: print(sum(1 for _ in make_reader(f).iter_messages()))")


def load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def mhri() -> str:
    exe = shutil.which("mhri-replay")
    if exe is None:
        sys.exit("mhri-replay is not on PATH: pip install -e . first")
    return exe


def timed(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                   env=env)
    return time.perf_counter() - t


def command_times(repeat: int, tmp: Path, baseline: Path | None) -> None:
    runs = {"python -c pass": [sys.executable, "-c", "pass"],
            "bare mcap iteration": [sys.executable, "-c", BARE, str(SAMPLE)],
            "mhri-replay task_01 --save x.rrd": [mhri(), str(SAMPLE), "--save",
                                                 str(tmp / "x.rrd")]}
    env = {}
    if baseline is not None:  # the same command from another source tree, first on the path
        runs["  the same, from --baseline"] = [sys.executable, "-m", "mhri_replay", str(SAMPLE),
                                               "--save", str(tmp / "b.rrd")]
        env["  the same, from --baseline"] = {**os.environ, "PYTHONPATH": str(baseline)}
    times: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(repeat):  # in turn, so that all meet the same load
        for name, cmd in runs.items():
            times[name].append(timed(cmd, tmp, env.get(name)))
    base = statistics.median(times["python -c pass"])
    print(f"1. the replay command, {repeat} runs each in turn (load {load()})")
    print(f"   {'':34s}{'median s':>9s}{'best s':>8s}{'x pass':>8s}")
    for name, t in times.items():
        print(f"   {name:34s}{statistics.median(t):9.2f}{min(t):8.2f}"
              f"{statistics.median(t) / base:8.1f}")
    med = statistics.median(times["mhri-replay task_01 --save x.rrd"])
    print(f"   replay command {med:.2f} s median: {'meets' if med <= TARGET_S else 'misses'} "
          f"the target of {TARGET_S:.0f} s")


def replay_sizes(name: str, log: Path, tmp: Path) -> dict[str, Path]:
    size = log.stat().st_size
    out = {}
    for cameras in ("video", "jpeg"):
        rrd = tmp / f"{log.stem}-{cameras}.rrd"
        seconds = timed([mhri(), str(log), "--save", str(rrd), "--cameras", cameras], tmp)
        ratio = rrd.stat().st_size / size
        verdict = "meets" if ratio <= TARGET_RATIO else "misses"
        print(f"   {name:22s} --cameras {cameras:5s} .rrd {rrd.stat().st_size / 1e6:7.2f} MB = "
              f"{ratio:.2f}x the log ({size / 1e6:.2f} MB), {verdict} {TARGET_RATIO}x; "
              f"replay {seconds:.1f} s")
        out[cameras] = rrd
    return out


def make_logs(tmp: Path, capture_s: float) -> tuple[Path, Path]:
    capture = tmp / "capture.mcap"
    subprocess.run([mhri(), "record", "capture", "--scene", "synthetic:640x480@30", "--eye",
                    "synthetic:640x480@30", "--duration", str(capture_s), "--out", str(capture)],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    people = tmp / "people.csv"
    people.write_text("id,role,name\nA,human,woman\nB,human,man\nrobot,robot,robot\n")
    vtt = tmp / "t.vtt"
    vtt.write_text("WEBVTT\n\n00:00:00.500 --> 00:00:02.000\n<v A>Hello there.\n\n"
                   "00:00:02.500 --> 00:00:04.000\n<v B>Hi, how are you?\n")
    imported = tmp / "imported.mcap"
    subprocess.run([mhri(), "record", "import", "-p", str(people), "--scene", str(GIF),
                    "--eye", str(GIF), "-t", str(vtt), "-o", str(imported)], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return capture, imported


def yellow_shown(png: bytes) -> bool:
    """The synthetic pattern's bar (pure yellow) covers some pixels of the screenshot."""
    import cv2
    import numpy as np

    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)  # BGR
    b, g, r = (img[..., i].astype(int) for i in range(3))
    return int(((r > 200) & (g > 200) & (b < 90)).sum()) > 200


def one_frame(capture: Path, tmp: Path) -> Path:
    """A recording of the capture's first scene frame alone: what the viewer takes to
    start and show one picture, the floor under the other two."""
    import rerun as rr

    from mhri_replay.logs.reader import SessionLog

    frame = next(iter(SessionLog(capture).frames(["scene"])))
    out = tmp / "one-frame.rrd"
    rec = rr.RecordingStream("mhri-replay", recording_id="one-frame")
    stream = rec.binary_stream()
    rec.log("cameras/scene", rr.EncodedImage(contents=frame.data, media_type="image/jpeg"))
    out.write_bytes(stream.read(flush=True) or b"")
    return out


def first_frame(rrd: Path, timeout_s: float, png_out: Path) -> float | None:
    from mhri_replay.viz.screenshot import viewer_page

    with viewer_page(rrd) as page:
        t0 = time.perf_counter()
        shot = b""
        while time.perf_counter() - t0 < timeout_s:
            shot = page.screenshot()
            if yellow_shown(shot):
                png_out.write_bytes(shot)
                return time.perf_counter() - t0
            page.wait_for_timeout(250)
        png_out.write_bytes(shot)
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--capture-s", type=float, default=25.0)
    ap.add_argument("--parts", default="1,2", help="which parts to run, e.g. 1,2,3 (3: the "
                    "web viewer)")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="a source tree of another version (git archive REF | tar -x -C DIR) "
                         "whose replay command is timed beside this one")
    ap.add_argument("--viewer-timeout", type=float, default=60.0)
    ap.add_argument("--out", type=Path, default=Path("bench-first-picture"),
                    help="folder for the viewer's screenshots")
    args = ap.parse_args()
    print(f"load average {load()}")
    with tempfile.TemporaryDirectory(prefix="bench-first-picture-") as t:
        tmp = Path(t)
        parts = set(args.parts.split(","))
        if "1" in parts:
            command_times(args.repeat, tmp, args.baseline)
        if not parts & {"2", "3"}:
            return
        capture, imported = make_logs(tmp, args.capture_s)
        print(f"2. recording sizes (load {load()})")
        rrds = replay_sizes(f"capture {args.capture_s:.0f} s", capture, tmp)
        replay_sizes("imported real video", imported, tmp)
        if "3" in parts:
            args.out.mkdir(parents=True, exist_ok=True)
            print(f"3. the web viewer's first camera frame (load {load()})")
            one = one_frame(capture, tmp)
            # The browser's first start compiles the viewer and fills its caches: once
            # untimed-as-such, then the floor and the two recordings warm.
            floor = {"one frame alone, cold browser": one, "one frame alone (floor)": one}
            for cameras, rrd in {**floor, **rrds}.items():
                png = args.out / f"first-frame-{len(list(args.out.iterdir()))}.png"
                s = first_frame(rrd, args.viewer_timeout, png)
                shown = (f"{s:.1f} s, {'meets' if s <= TARGET_VIEWER_S else 'misses'} the "
                         f"target of {TARGET_VIEWER_S:.0f} s" if s is not None
                         else f"not within {args.viewer_timeout:.0f} s")
                print(f"   {cameras:5s} ({rrd.stat().st_size / 1e6:.1f} MB): "
                      f"first frame {shown}; screenshot {png}")
    print(f"load average {load()}")


if __name__ == "__main__":
    main()
