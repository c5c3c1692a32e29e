"""Import time of a ROS bag against the same clip from video files.

\b
    python bench/bench_bag_import.py                  # a minute, 3 runs each
    python bench/bench_bag_import.py --seconds 20 --runs 1 --faces

The session: the real two-person clip of tests/data/real/faces (480x270, 12.5 fps)
looped to ``--seconds`` on two cameras, the real pyannote speech looped beside it, one
utterance every 3 s. Written once as a ROS 2 bag in MCAP storage (rosbags' writer:
two ``sensor_msgs/CompressedImage`` JPEG topics, ``AudioDataStamped``, ROS4HRI
``LiveSpeech``), and as two mp4v files (the same frames), a WAV and a CSV transcript.
Then ``mhri-replay record import`` runs on each, as a user runs it (a process, startup
included), without the faces pass unless ``--faces`` (it costs the same on both).

Printed beside them, in the same run: ``python -c pass`` (a process's start) and a bare
MCAP iteration of the bag (the mcap library reading every message: the floor under any
reader of the file). The load (``os.getloadavg``) is printed first: timings on a busy
machine are noisy.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import wave
from pathlib import Path

import click
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # tests/bag_factory.py: the bag writer

from bag_factory import NS, T0, BagWriter, real_session  # noqa: E402

PEOPLE = "id,role,name,aliases\nA,human,Diane,v7kd2\nB,human,Sheila,vq3b8\nrobot,robot,ARI,\n"


def make_inputs(folder: Path, seconds: float) -> tuple[Path, list[str]]:
    """The bag (a rosbag2 folder) and the video-file import's arguments."""
    import cv2

    s = real_session()
    n = round(seconds * 12.5)
    frames = [k % len(s.frames) for k in range(n)]
    times = [T0 + round(k * NS / 12.5) for k in range(n)]
    pcm = np.resize(s.pcm, round(seconds * 16000)).astype("<i2")
    utts = [
        (T0 + round(t * NS), T0 + round((t + 2.0) * NS), "AB"[k % 2], f"utterance {k}")
        for k, t in enumerate(np.arange(0.5, seconds - 2.5, 3.0))
    ]
    (folder / "people.csv").write_text(PEOPLE)
    bag_path = folder / "bag"
    bag = BagWriter(bag_path, "mcap")
    events = []
    for k, t in zip(frames, times, strict=True):
        for topic in ("/scene_camera/image/compressed", "/head_camera/image/compressed"):
            events.append(
                (
                    t,
                    topic,
                    "sensor_msgs/msg/CompressedImage",
                    bag.msg(
                        "sensor_msgs/msg/CompressedImage",
                        header=bag.header(t, topic),
                        format="jpeg",
                        data=np.frombuffer(s.jpegs[k], np.uint8),
                    ),
                )
            )
    events.append(
        (
            T0,
            "/audio/audio_info",
            "audio_common_msgs/msg/AudioInfo",
            bag.msg(
                "audio_common_msgs/msg/AudioInfo",
                channels=1,
                sample_rate=16000,
                sample_format="S16LE",
                bitrate=0,
                coding_format="wave",
            ),
        )
    )
    for k in range(0, len(pcm), 1600):
        t = T0 + round(k * NS / 16000)
        events.append(
            (
                t,
                "/audio/audio_stamped",
                "audio_common_msgs/msg/AudioDataStamped",
                bag.msg(
                    "audio_common_msgs/msg/AudioDataStamped",
                    header=bag.header(t),
                    audio=bag.msg(
                        "audio_common_msgs/msg/AudioData",
                        data=np.frombuffer(pcm[k : k + 1600].tobytes(), np.uint8),
                    ),
                ),
            )
        )
    for a, b, who, text in utts:
        topic = f"/humans/voices/{'v7kd2' if who == 'A' else 'vq3b8'}/speech"
        for t, inc, fin in ((a, text, ""), (b, "", text)):
            events.append(
                (
                    t,
                    topic,
                    "hri_msgs/msg/LiveSpeech",
                    bag.msg(
                        "hri_msgs/msg/LiveSpeech",
                        header=bag.header(t),
                        incremental=inc,
                        final=fin,
                        confidence=0.9,
                        language="en",
                    ),
                )
            )
    for t, topic, msgtype, msg in sorted(events, key=lambda e: e[0]):
        bag.write(topic, msgtype, t, msg)
    bag.close()
    # the same clip as files
    for name in ("scene.mp4", "eye.mp4"):
        out = cv2.VideoWriter(str(folder / name), cv2.VideoWriter_fourcc(*"mp4v"), 12.5, (480, 270))
        for k in frames:
            out.write(s.frames[k])
        out.release()
    with wave.open(str(folder / "mic.wav"), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(16000)
        w.writeframes(pcm.tobytes())
    (folder / "t.csv").write_text(
        "start,end,speaker,text\n"
        + "".join(
            f"{(a - T0) / NS:.3f},{(b - T0) / NS:.3f},{who},{text}\n" for a, b, who, text in utts
        )
    )
    files = [
        "-p",
        str(folder / "people.csv"),
        "--scene",
        str(folder / "scene.mp4"),
        "--eye",
        str(folder / "eye.mp4"),
        "--audio",
        str(folder / "mic.wav"),
        "-t",
        str(folder / "t.csv"),
        "--start",
        str(T0 / NS),
    ]
    return bag_path, files


def timed(args: list[str], runs: int, out: Path | None = None) -> float:
    """Best wall seconds of ``args`` as a process (``out``, the log it writes, removed
    before each run)."""
    best = float("inf")
    for _ in range(runs):
        if out is not None:
            out.unlink(missing_ok=True)
        t = time.perf_counter()
        subprocess.run(args, check=True, capture_output=True)
        best = min(best, time.perf_counter() - t)
    return best


def mcap_iteration(path: Path, runs: int) -> tuple[float, int]:
    """Best seconds to read every message of ``path`` with the mcap library."""
    from mcap.reader import make_reader

    out, n = [], 0
    for _ in range(runs):
        t = time.perf_counter()
        with path.open("rb") as f:
            n = sum(1 for _ in make_reader(f).iter_messages(log_time_order=False))
        out.append(time.perf_counter() - t)
    return min(out), n


@click.command()
@click.option("--seconds", type=float, default=60.0, show_default=True)
@click.option("--runs", type=int, default=3, show_default=True)
@click.option("--faces", is_flag=True, help="With the faces pass (both imports).")
def main(seconds: float, runs: int, faces: bool) -> None:
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    tool = [sys.executable, "-m", "mhri_replay"]
    with tempfile.TemporaryDirectory(prefix="bench-bag-") as tmp:
        folder = Path(tmp)
        bag, files = make_inputs(folder, seconds)
        size = sum(f.stat().st_size for f in bag.iterdir())
        print(
            f"{seconds:.0f} s of two 480x270 12.5 fps cameras (JPEG), 16 kHz audio, an "
            f"utterance every 3 s; the bag {size / 1e6:.1f} MB"
        )
        extra = [] if faces else ["--no-faces"]
        pass_s = timed([sys.executable, "-c", "pass"], runs)
        it_s, n = mcap_iteration(next(bag.glob("*.mcap")), runs)
        out = folder / "out.mcap"
        bag_s = timed(
            [
                *tool,
                "record",
                "import",
                "--bag",
                str(bag),
                "-p",
                str(folder / "people.csv"),
                "-o",
                str(out),
                *extra,
            ],
            runs,
            out,
        )
        video_s = timed([*tool, "record", "import", *files, "-o", str(out), *extra], runs, out)
    print(f"python -c pass                      {pass_s:8.3f} s")
    print(f"bare MCAP iteration of the bag      {it_s:8.3f} s  ({n} messages)")
    print(f"record import --bag (ROS 2 MCAP)    {bag_s:8.3f} s  {seconds / bag_s:6.1f}x real time")
    print(
        f"record import --scene/--eye (mp4v)  {video_s:8.3f} s  {seconds / video_s:6.1f}x real time"
    )
    print(
        f"bag / files                         {bag_s / video_s:8.2f}  "
        f"(best of {runs}; the faces pass {'on' if faces else 'off'})"
    )


if __name__ == "__main__":
    main()
