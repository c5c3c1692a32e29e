"""`mhri-replay record capture` with video files and generated frames standing in for
cameras, and a WAV file for the microphone."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from test_import import REAL, make_video

from mhri_replay.core.constants import TOPIC_CAPTURE_STATS
from mhri_replay.logs.reader import SessionLog
from mhri_replay.recorders.capture import CaptureConfig, capture


def final_stats(log: SessionLog) -> dict:
    return json.loads(list(log.messages([TOPIC_CAPTURE_STATS]))[-1].data)


def test_capture_from_files_and_wav(tmp_path: Path) -> None:
    scene = make_video(tmp_path / "scene.mp4", 1.5, size=(64, 48))
    eye = make_video(tmp_path / "eye.avi", 2.0, size=(80, 60))
    out = tmp_path / "cap.mcap"
    lines: list[str] = []
    stats = capture(
        CaptureConfig(
            str(scene), str(eye), out, mic=str(REAL / "pyannote_sample.wav"), size=(32, 24)
        ),
        lines.append,
    )
    assert stats.stopped_by == "a camera ended"
    log = SessionLog(out)
    assert not log.truncated
    frames = {c: [f.t_ns for f in log.frames([c])] for c in ("scene", "robot_eye")}
    assert 40 <= len(frames["scene"]) <= 46  # the 1.5 s file, played at its 30 fps
    assert len(frames["robot_eye"]) >= len(frames["scene"]) - 3
    # One monotonic clock: frames of both cameras interleave, 1/30 s apart.
    gaps = [b - a for a, b in zip(frames["scene"], frames["scene"][1:], strict=False)]
    assert 25e6 < sorted(gaps)[len(gaps) // 2] < 42e6
    assert abs(frames["scene"][0] - frames["robot_eye"][0]) < 100e6
    assert log.topics["/audio/mic"].count >= 10
    s = final_stats(log)
    assert s["frames_captured"]["scene"] == len(frames["scene"])
    assert s["frames_dropped"] == {"scene": 0, "robot_eye": 0}
    assert log.topics["/transcript"].count == 0  # declared, for the transcript to come
    assert lines and "dropped" in lines[0]


@pytest.mark.slow
def test_ctrl_c_finishes_the_log(tmp_path: Path) -> None:
    out = tmp_path / "live.mcap"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "mhri_replay",
            "record",
            "capture",
            "--scene",
            "synthetic:160x120@30",
            "--eye",
            "synthetic:160x120@30",
            "-o",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # As from a terminal: a runner started in the background hands its children
        # SIGINT ignored, and Python then installs no KeyboardInterrupt handler.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        for line in proc.stderr:  # live counters, one line a second
            if float(line.split()[0]) >= 2.0:
                break
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert "stopped by Ctrl-C" in stdout
    log = SessionLog(out)
    assert not log.truncated
    assert log.topics["/camera/scene/compressed"].count >= 2 * 30
    assert final_stats(log)["frames_dropped"] == {"scene": 0, "robot_eye": 0}


def test_bad_camera_is_one_line(tmp_path: Path, capsys) -> None:
    from mhri_replay.cli import main  # in-process: the one line and exit code 2 of cli.py

    argv = ["record", "capture", "--scene", str(tmp_path / "nope.mp4")]
    rc = main([*argv, "--eye", "synthetic:8x8@1", "-o", str(tmp_path / "x.mcap")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "no such camera" in err and "Traceback" not in err
    assert err.count("\n") == 1, err
    assert not (tmp_path / "x.mcap").exists()
