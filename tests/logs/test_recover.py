"""`mhri-replay recover`: cut-off, damaged and killed logs; the results pass Rerun's
`rerun mcap check` and hold exactly the messages of the chunks that survived."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from mhri_replay.cli import main
from mhri_replay.core.constants import CAMERA_TOPICS, ROLE_HUMAN, ROLE_ROBOT
from mhri_replay.logs.format import Camera, Participant, SessionInfo, Utterance
from mhri_replay.logs.reader import SessionLog
from mhri_replay.logs.recover import recover
from mhri_replay.logs.writer import SessionWriter

RERUN = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
NS = 1_000_000_000
T0 = 1_700_000_000 * NS


def rerun_check(path: Path) -> None:
    proc = subprocess.run(
        [RERUN, "mcap", "check", str(path)], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def messages(path: Path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        return [
            (c.topic, m.log_time, m.data)
            for _, c, m in make_reader(f).iter_messages(log_time_order=False)
        ]


@pytest.fixture
def log(tmp_path: Path) -> Path:
    """6 s of two 10 fps cameras with made-up JPEG bytes and one utterance a second."""
    info = SessionInfo(
        "s",
        "casual",
        (Participant("robot", ROLE_ROBOT, "r"), Participant("A", ROLE_HUMAN, "a")),
        tuple(Camera(c, t, 8, 8, 10.0) for c, t in CAMERA_TOPICS.items()),
    )
    path = tmp_path / "full.mcap"
    with SessionWriter(path, info) as w:
        for k in range(60):
            t = T0 + k * NS // 10
            for cam in CAMERA_TOPICS:
                w.write_image(cam, t, os.urandom(2000))
            if k % 10 == 9:
                w.write_utterance(Utterance(f"u{k}", t - NS // 2, t, "A", f"utterance {k}"))
    return path


def test_intact_log_is_recovered_whole(tmp_path: Path, log: Path) -> None:
    out = tmp_path / "out.mcap"
    assert main(["recover", str(log), "-o", str(out)]) == 0
    assert messages(out) == messages(log)
    rerun_check(out)
    assert SessionLog(out).info.session_id == "s"


@pytest.mark.parametrize("fraction", [0.3, 0.55, 0.8, 0.97])
def test_cut_off_log(tmp_path: Path, log: Path, fraction: float) -> None:
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    with open(log, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    whole = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= len(cut.read_bytes())]
    out = tmp_path / "out.mcap"
    report = recover(cut, out)
    assert report.exit_code == 3 and report.chunks_recovered == len(whole)
    got, full = messages(out), messages(log)
    # Exactly the messages of the whole chunks: a prefix of the original.
    assert got == full[: len(got)]
    assert got[-1][1] == max(c.message_end_time for c in whole)
    rerun_check(out)
    SessionLog(out).labels()


def test_damaged_chunk_is_skipped(tmp_path: Path, log: Path) -> None:
    data = bytearray(log.read_bytes())
    with open(log, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    bad = chunks[2]
    data[bad.chunk_start_offset + bad.chunk_length // 2] ^= 0x5A
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(bytes(data))
    out = tmp_path / "out.mcap"
    assert main(["recover", str(broken), "-o", str(out)]) == 3
    got, full = messages(out), messages(log)
    lost = [m for m in full if m not in got]
    assert lost and all(bad.message_start_time <= t <= bad.message_end_time for _, t, _ in lost)
    assert len(got) + len(lost) == len(full)
    rerun_check(out)


def test_damaged_length_resyncs(tmp_path: Path, log: Path) -> None:
    data = bytearray(log.read_bytes())
    with open(log, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    bad = chunks[1]
    data[bad.chunk_start_offset + 1 : bad.chunk_start_offset + 9] = (1 << 60).to_bytes(8, "little")
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(bytes(data))
    report = recover(broken, tmp_path / "out.mcap")
    assert report.exit_code == 3 and report.unreadable
    assert report.chunks_recovered == len(chunks) - 1
    rerun_check(tmp_path / "out.mcap")


def test_nothing_to_recover(tmp_path: Path, capsys) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a log at all " * 100)
    out = tmp_path / "out.mcap"
    assert main(["recover", str(junk), "-o", str(out)]) == 1
    assert not out.exists()
    assert "nothing could be recovered" in capsys.readouterr().out


@pytest.mark.slow
def test_killed_capture_loses_at_most_a_second(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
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
            str(path),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        for line in proc.stderr:  # live counters, one line a second
            if float(line.split()[0]) >= 3.0:
                break
        time.sleep(0.75)  # late inside a chunk: about the most a kill can lose
        killed_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    out = tmp_path / "fixed.mcap"
    report = recover(path, out)
    assert report.exit_code == 3  # a killed recorder never wrote its end
    rerun_check(out)
    fixed = SessionLog(out)
    assert not fixed.truncated
    for cam in CAMERA_TOPICS:
        times = [f.t_ns for f in fixed.frames([cam])]
        assert len(times) >= 3 * 30
        assert max(b - a for a, b in zip(times, times[1:], strict=False)) < 0.1 * NS  # no holes
        lost_s = (killed_ns - times[-1]) / NS
        assert lost_s <= 1.0 + 0.3, f"{cam}: lost the last {lost_s:.2f} s"
