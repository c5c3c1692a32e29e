"""Time to the first picture: the replay command as a user runs it, recording sizes, the web viewer.

    python bench/bench_first_picture.py                    # everything, in one run
    python bench/bench_first_picture.py --parts 1,2        # without the web viewer
    python bench/bench_first_picture.py --repeat 5 --capture-s 30 --clip-s 60
    git archive main | tar -x -C /tmp/before   # a previous version, beside this one:
    python bench/bench_first_picture.py --parts 1 --baseline /tmp/before

Three parts, each with its baselines measured in the same run:

1. The whole ``mhri-replay mhri_replay/sample_logs/task_01.mcap --save x.rrd``, a
   fresh process as a user starts it (imports, model, t-SNE, encoding, writing),
   beside ``python -c pass`` and a bare iteration of every message of the same file
   with the mcap library, each run --repeat times in turn; median and best wall time,
   and each as a multiple of ``pass`` and of the bare iteration. Target: at most 3 s
   best of 3 on the measuring machine, about 17x the bare iteration.
2. Recording sizes. The recording's fixed part: the .rrd of a session of one
   utterance and three tiny frames (``record import --blank-video 64x48@1``), which is
   the schemas, the blueprint, the styles and the t-SNE reference maps; target at most
   0.3 MB. Then the .rrd against its log, with the cameras as video (the default) and
   as the log's JPEG frames (``--cameras jpeg``), for a capture (``record capture`` of
   two synthetic 640x480 cameras at 30 fps, --capture-s seconds) and for an imported
   real clip of --clip-s seconds (the real face clip
   tests/data/real/faces/two_people_head_pose.gif looped as both cameras, with the real
   tests/data/real/pyannote_sample.wav looped as its microphone, faces found at one key
   frame a second). Target: at most 0.5x the log.
3. The web viewer, in the system chromium through Playwright: seconds from asking for
   the page until the recording's cameras show, for a recording of one frame alone (the
   viewer's own start on a software rasteriser: once with a cold browser, then as the
   reference), the sample's recording of part 1 (its 1,821 JPEGs a camera, as
   --cameras auto keeps 160 x 120 frames) and the same as H.264 (--cameras video), a
   real clip, a 3-way
   diff of the sample (a picture in the scene camera's view) and the capture's video
   recording (its first frame: the synthetic pattern's yellow bar); each also as
   seconds after the reference. Target: within 10 s of the viewer's own start, at a
   load under 2. The last screenshot of each is saved in --out.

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
REAL = REPO / "tests" / "data" / "real"
GIF = REAL / "faces" / "two_people_head_pose.gif"
WAV = REAL / "pyannote_sample.wav"
TARGET_S, TARGET_BARE, TARGET_RATIO, TARGET_VIEWER_S, TARGET_FIXED_MB = 3.0, 17, 0.5, 10.0, 0.3
PEOPLE = "id,role,name\nA,human,woman\nB,human,man\nrobot,robot,robot\n"
BARE = (
    "import sys; from mcap.reader import make_reader\n"
    "with open(sys.argv[1], 'rb') as f: print(sum(1 for _ in make_reader(f).iter_messages()))"
)


def load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def mhri() -> str:
    exe = shutil.which("mhri-replay")
    if exe is None:
        sys.exit("mhri-replay is not on PATH: pip install -e . first")
    return exe


def timed(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> float:
    t = time.perf_counter()
    subprocess.run(
        cmd, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env
    )
    return time.perf_counter() - t


def command_times(repeat: int, tmp: Path, baseline: Path | None) -> None:
    runs = {
        "python -c pass": [sys.executable, "-c", "pass"],
        "bare mcap iteration": [sys.executable, "-c", BARE, str(SAMPLE)],
        "mhri-replay task_01 --save x.rrd": [mhri(), str(SAMPLE), "--save", str(tmp / "x.rrd")],
    }
    env = {}
    if baseline is not None:  # the same command from another source tree, first on the path
        runs["  the same, from --baseline"] = [
            sys.executable,
            "-m",
            "mhri_replay",
            str(SAMPLE),
            "--save",
            str(tmp / "b.rrd"),
        ]
        env["  the same, from --baseline"] = {**os.environ, "PYTHONPATH": str(baseline)}
    times: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(repeat):  # in turn, so that all meet the same load
        for name, cmd in runs.items():
            times[name].append(timed(cmd, tmp, env.get(name)))
    base, bare = min(times["python -c pass"]), min(times["bare mcap iteration"])
    print(f"1. the replay command, {repeat} runs each in turn (load {load()})")
    print(f"   {'':34s}{'median s':>9s}{'best s':>8s}{'x pass':>8s}{'x bare':>8s}  (of the bests)")
    for name, t in times.items():
        print(
            f"   {name:34s}{statistics.median(t):9.2f}{min(t):8.2f}"
            f"{min(t) / base:8.1f}{min(t) / bare:8.1f}"
        )
    best = min(times["mhri-replay task_01 --save x.rrd"])
    print(
        f"   replay command {best:.2f} s best of {repeat} = {best / bare:.1f}x the bare "
        f"iteration: {'meets' if best / bare <= TARGET_BARE else 'misses'} the target of "
        f"about {TARGET_BARE}x ({TARGET_S:.0f} s on the measuring machine)"
    )
    return tmp / "x.rrd"


def fixed_part(tmp: Path) -> None:
    """The .rrd of one utterance and three 64x48 frames a camera: the recording's fixed
    part (what every recording holds whatever its length)."""
    (tmp / "people.csv").write_text(PEOPLE)
    (tmp / "one.vtt").write_text("WEBVTT\n\n00:00:00.500 --> 00:00:02.000\n<v A>Hello there.\n")
    log, rrd = tmp / "one.mcap", tmp / "one.rrd"
    subprocess.run(
        [
            mhri(),
            "record",
            "import",
            "-p",
            str(tmp / "people.csv"),
            "--blank-video",
            "64x48@1",
            "-t",
            str(tmp / "one.vtt"),
            "-o",
            str(log),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    timed([mhri(), str(log), "--save", str(rrd)], tmp)
    mb = rrd.stat().st_size / 1e6
    print(
        f"   the recording's fixed part (one utterance, 3 frames of 64x48 a camera): "
        f"{mb:.3f} MB, {'meets' if mb <= TARGET_FIXED_MB else 'misses'} the target of "
        f"{TARGET_FIXED_MB} MB"
    )


def replay_sizes(name: str, log: Path, tmp: Path) -> dict[str, Path]:
    size = log.stat().st_size
    out = {}
    for cameras in ("video", "jpeg"):
        rrd = tmp / f"{log.stem}-{cameras}.rrd"
        seconds = timed([mhri(), str(log), "--save", str(rrd), "--cameras", cameras], tmp)
        ratio = rrd.stat().st_size / size
        verdict = "meets" if ratio <= TARGET_RATIO else "misses"
        print(
            f"   {name:22s} --cameras {cameras:5s} .rrd {rrd.stat().st_size / 1e6:7.2f} MB = "
            f"{ratio:.2f}x the log ({size / 1e6:.2f} MB), {verdict} {TARGET_RATIO}x; "
            f"replay {seconds:.1f} s"
        )
        out[cameras] = rrd
    return out


def looped_clip(tmp: Path, seconds: float) -> tuple[Path, Path]:
    """The real face clip looped to ``seconds`` (an MJPG .avi at the clip's own rate) and
    the real two-speaker recording looped as long, as a WAV."""
    import wave

    import cv2

    cap = cv2.VideoCapture(str(GIF))
    fps = cap.get(cv2.CAP_PROP_FPS) or 12.5
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    video = tmp / "clip.avi"
    h, w = frames[0].shape[:2]
    out = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    for k in range(round(seconds * fps)):
        out.write(frames[k % len(frames)])
    out.release()
    audio = tmp / "clip.wav"
    with wave.open(str(WAV), "rb") as src:
        params, pcm = src.getparams(), src.readframes(src.getnframes())
        need = round(seconds * src.getframerate()) * src.getsampwidth() * src.getnchannels()
    with wave.open(str(audio), "wb") as dst:
        dst.setparams(params)
        dst.writeframes((pcm * (need // len(pcm) + 1))[:need])
    return video, audio


def make_capture(tmp: Path, capture_s: float) -> Path:
    capture = tmp / "capture.mcap"
    subprocess.run(
        [
            mhri(),
            "record",
            "capture",
            "--scene",
            "synthetic:640x480@30",
            "--eye",
            "synthetic:640x480@30",
            "--duration",
            str(capture_s),
            "--out",
            str(capture),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return capture


def make_logs(tmp: Path, capture_s: float, clip_s: float) -> tuple[Path, Path]:
    capture = make_capture(tmp, capture_s)
    people = tmp / "people.csv"
    people.write_text(PEOPLE)
    video, audio = looped_clip(tmp, clip_s)
    vtt = tmp / "t.vtt"
    cues = ["WEBVTT", ""]
    for k, t in enumerate(range(0, int(clip_s) - 3, 5)):  # a turn every 5 s, A and B in turn
        cues += [
            f"00:{t // 60:02d}:{t % 60:02d}.500 --> 00:{(t + 3) // 60:02d}:{(t + 3) % 60:02d}.000",
            f"<v {'AB'[k % 2]}>Turn {k} of the clip.",
            "",
        ]
    vtt.write_text("\n".join(cues))
    imported = tmp / "imported.mcap"
    subprocess.run(
        [
            mhri(),
            "record",
            "import",
            "-p",
            str(people),
            "--scene",
            str(video),
            "--eye",
            str(video),
            "--audio",
            str(audio),
            "-t",
            str(vtt),
            "--faces-rate",
            "1",
            "-o",
            str(imported),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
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


# Where the scene camera's view lies at 1400x900 (x0, y0, x1, y1) in each layout: the
# replay's left column (its upper third with a microphone, whose voice activity sits under
# the cameras), the diff's right column.
SCENE_REPLAY, SCENE_REPLAY_AUDIO, SCENE_DIFF = (
    (10, 70, 370, 380),
    (10, 70, 370, 290),
    (1010, 70, 1390, 280),
)


def scene_shown(rect: tuple[int, int, int, int]):
    """A test of a screenshot: the viewer is up (its light top bar, not the dark loading
    page) and the camera's view (``rect``) holds a picture, i.e. at least 30 % of its
    pixels are off the empty view's white (the face boxes, their labels and the
    addressing arrows, which come before the frames, cover under 10 %)."""

    def shown(png: bytes) -> bool:
        import cv2
        import numpy as np

        img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).astype(np.int16)
        if float(img[2:30, 400:1000].mean()) < 200:  # the loading page, or no viewer yet
            return False
        x0, y0, x1, y1 = rect
        return float((np.abs(img[y0:y1, x0:x1] - 255).max(-1) > 24).mean()) >= 0.3

    return shown


def first_frame(rrd: Path, timeout_s: float, png_out: Path, shown=yellow_shown) -> float | None:
    from mhri_replay.viz.screenshot import viewer_page

    with viewer_page(rrd) as page:
        t0 = time.perf_counter()
        shot = b""
        while time.perf_counter() - t0 < timeout_s:
            try:  # a loaded software rasteriser can take longer than Playwright's 30 s
                shot = page.screenshot(timeout=timeout_s * 1000)
            except Exception as e:  # Playwright's TimeoutError
                print(f"   (screenshot failed: {str(e).splitlines()[0]})")
                continue
            if shown(shot):
                png_out.write_bytes(shot)
                return time.perf_counter() - t0
            page.wait_for_timeout(250)
        png_out.write_bytes(shot)
    return None


def viewer_recordings(
    tmp: Path, capture: Path, sample_rrd: Path, capture_rrd: Path
) -> list[tuple[str, Path, object]]:
    """The recordings the viewer is timed on, each with its test of a shown picture: the
    sample as video (the default) and as JPEG (the baseline), a real clip (the real face
    clip as both cameras with the real two-speaker audio, as ``docs_screenshots`` makes
    it), a 3-way diff of the sample, and the capture."""
    examples = REPO / "docs" / "examples"
    sample_video, clip_log, clip_rrd, diff_rrd = (
        tmp / "sample-video.rrd",
        tmp / "clip.mcap",
        tmp / "clip.rrd",
        tmp / "diff3.rrd",
    )
    timed([mhri(), str(SAMPLE), "--save", str(sample_video), "--cameras", "video"], tmp)
    subprocess.run(
        [
            mhri(),
            "record",
            "import",
            "-p",
            str(examples / "clip_people.csv"),
            "--scene",
            str(GIF),
            "--eye",
            str(GIF),
            "-t",
            str(examples / "clip.vtt"),
            "-a",
            str(examples / "clip_table.csv"),
            "--audio",
            str(WAV),
            "-o",
            str(clip_log),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    timed([mhri(), str(clip_log), "--save", str(clip_rrd)], tmp)
    timed(
        [
            mhri(),
            "diff",
            "--model",
            "default",
            "--model",
            "rule:gaze",
            "--model",
            "rule:text",
            str(SAMPLE),
            "--save",
            str(diff_rrd),
        ],
        tmp,
    )
    one = one_frame(capture, tmp)
    return [
        ("one frame alone, cold browser", one, yellow_shown),
        ("one frame alone (the reference)", one, yellow_shown),
        ("the sample (auto: its JPEGs)", sample_rrd, scene_shown(SCENE_REPLAY)),
        ("the sample, --cameras video", sample_video, scene_shown(SCENE_REPLAY)),
        ("a real clip (4.5 s in 30 s)", clip_rrd, scene_shown(SCENE_REPLAY_AUDIO)),
        ("a 3-way diff of the sample", diff_rrd, scene_shown(SCENE_DIFF)),
        ("a 30-s capture's first frame", capture_rrd, yellow_shown),
    ]


def viewer_times(
    capture: Path, sample_rrd: Path, capture_rrd: Path, tmp: Path, timeout_s: float, out: Path
) -> None:
    out.mkdir(parents=True, exist_ok=True)
    runs = viewer_recordings(tmp, capture, sample_rrd, capture_rrd)
    base = timed([sys.executable, "-c", "pass"], tmp)
    bare = timed([sys.executable, "-c", BARE, str(SAMPLE)], tmp)
    print(
        f"3. the web viewer: seconds until the cameras show (load {load()}; python -c pass "
        f"{base:.2f} s, a bare iteration of the sample {bare:.2f} s)"
    )
    # The browser's first start compiles the viewer and fills its caches: once with a
    # cold browser, then the reference and the recordings warm.
    floor = None
    for k, (name, rrd, shown) in enumerate(runs):
        png = out / f"viewer-{k}.png"
        s = first_frame(rrd, timeout_s, png, shown)
        if name.endswith("(the reference)"):
            floor = s
        after = (
            ""
            if s is None or floor is None or k < 2
            else (
                f", {s - floor:+.1f} s after the viewer's own start ({floor:.1f} s): "
                f"{'meets' if s - floor <= TARGET_VIEWER_S else 'misses'} the target of "
                f"{TARGET_VIEWER_S:.0f} s"
            )
        )
        shown_s = f"{s:.1f} s" if s is not None else f"not within {timeout_s:.0f} s"
        print(
            f"   {name:34s} ({rrd.stat().st_size / 1e6:5.2f} MB): {shown_s}{after}; "
            f"load {load()}; screenshot {png}",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--capture-s", type=float, default=30.0)
    ap.add_argument(
        "--clip-s",
        type=float,
        default=60.0,
        help="seconds of the imported real clip (the face clip looped)",
    )
    ap.add_argument(
        "--parts",
        default="1,2,3",
        help="which parts to run, e.g. 1,2 (3: the "
        "web viewer, which needs playwright and chromium)",
    )
    ap.add_argument(
        "--baseline",
        type=Path,
        default=None,
        help="a source tree of another version (git archive REF | tar -x -C DIR) "
        "whose replay command is timed beside this one",
    )
    ap.add_argument("--viewer-timeout", type=float, default=240.0)
    ap.add_argument(
        "--out",
        type=Path,
        default=Path("bench-first-picture"),
        help="folder for the viewer's screenshots",
    )
    args = ap.parse_args()
    print(f"load average {load()}")
    with tempfile.TemporaryDirectory(prefix="bench-first-picture-") as t:
        tmp = Path(t)
        parts = set(args.parts.split(","))
        sample_rrd = tmp / "x.rrd"
        if "1" in parts:
            command_times(args.repeat, tmp, args.baseline)
        elif "3" in parts:  # the sample's recording alone, for the viewer
            timed([mhri(), str(SAMPLE), "--save", str(sample_rrd)], tmp)
        if "2" in parts:
            print(f"2. recording sizes (load {load()})")
            fixed_part(tmp)
            capture, imported = make_logs(tmp, args.capture_s, args.clip_s)
            capture_rrd = replay_sizes(f"capture {args.capture_s:.0f} s", capture, tmp)["video"]
            replay_sizes(f"real clip {args.clip_s:.0f} s", imported, tmp)
        elif "3" in parts:  # the capture and its video recording alone, for the viewer
            capture, capture_rrd = make_capture(tmp, args.capture_s), tmp / "capture-video.rrd"
            timed([mhri(), str(capture), "--save", str(capture_rrd), "--cameras", "video"], tmp)
        if "3" in parts:
            viewer_times(capture, sample_rrd, capture_rrd, tmp, args.viewer_timeout, args.out)
    print(f"load average {load()}")


if __name__ == "__main__":
    main()
