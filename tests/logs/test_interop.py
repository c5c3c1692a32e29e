"""Readers this project did not write read our logs: Rerun's MCAP importer and the
TypeScript reader @mcap/core (CRCs checked), on a factory log and every sample log."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from conftest import REPO, SAMPLE_LOGS

from mhri_replay.core.constants import CAMERA_TOPICS
from mhri_replay.logs.reader import SessionLog

# Rerun's CLI: the one beside this Python (a virtual environment not activated), else the
# one on the PATH
_BESIDE = Path(sys.executable).with_name("rerun")
RERUN = str(_BESIDE) if _BESIDE.is_file() else shutil.which("rerun") or "rerun"
TS_READER = REPO / "tests" / "ts_reader"
SAMPLES = sorted(SAMPLE_LOGS.glob("*.mcap"))
SAMPLE_PARAMS = [pytest.param(p, id=p.name) for p in SAMPLES]


def test_the_sample_logs_are_there():
    assert len(SAMPLES) >= 3, f"the package's sample logs are missing from {SAMPLE_LOGS}"


@pytest.fixture(scope="module")
def factory_log(tmp_path_factory):
    from conftest import write_log

    return write_log(
        tmp_path_factory.mktemp("interop") / "factory.mcap", seconds=4, audio=True
    ).path


def rerun_checks(log_path: Path, tmp: Path) -> None:
    from rerun.chunk import RrdReader

    r = subprocess.run(
        [RERUN, "mcap", "check", str(log_path)], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stdout + r.stderr
    status = [
        line.split() for line in r.stdout.splitlines() if line.split()[:1] in (["ok"], ["error"])
    ]
    topics = {row[3]: row[0] for row in status if len(row) >= 4}
    assert all(topics.get(t) == "ok" for t in CAMERA_TOPICS.values()), r.stdout
    assert all(s == "ok" for s in topics.values()), r.stdout

    rrd = tmp / (log_path.stem + ".rrd")
    r = subprocess.run(
        [RERUN, "mcap", "convert", str(log_path), "-o", str(rrd)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0 and rrd.exists(), r.stderr
    # Read the recording back with Rerun's own reader: each camera's entity must hold
    # EncodedImage blobs, one per frame, byte for byte the logged JPEGs.
    blobs: dict[str, list[bytes]] = {t: [] for t in CAMERA_TOPICS.values()}
    for chunk in RrdReader(rrd).stream():
        if chunk.entity_path not in blobs:
            continue
        batch = chunk.to_record_batch()
        for f in batch.schema:
            if (f.metadata or {}).get(b"rerun:component") == b"EncodedImage:blob":
                for row in batch.column(f.name).to_pylist():
                    if row:
                        blobs[chunk.entity_path].append(bytes(row[0]))
    log = SessionLog(log_path)
    for camera, topic in CAMERA_TOPICS.items():
        ours = [fr.data for fr in log.frames([camera])]
        assert ours, f"{topic} holds no frames"
        assert Counter(blobs[topic]) == Counter(ours), f"{topic}: images differ in the .rrd"


def ts_counts(log_path: Path) -> dict:
    if not (TS_READER / "node_modules" / "@mcap" / "core").is_dir():
        pytest.skip("tests/ts_reader/node_modules is absent: run `npm ci --prefix tests/ts_reader`")
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed")
    r = subprocess.run(
        [node, str(TS_READER / "read.mjs"), str(log_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def check_ts(log_path: Path) -> None:
    out = ts_counts(log_path)
    log = SessionLog(log_path)
    ours = Counter(m.topic for m in log.messages())
    assert out["topics"] == dict(ours)
    assert out["topics"] == {t: s.count for t, s in log.topics.items() if s.count}
    assert out["in_time_order"] is True and out["messages"] == sum(ours.values())


def test_rerun_reads_factory_log(factory_log, tmp_path):
    rerun_checks(factory_log, tmp_path)


def test_ts_reader_reads_factory_log(factory_log):
    check_ts(factory_log)


def test_ts_reader_finds_damage(factory_log, tmp_path):
    """The TypeScript reader is a real check: a flipped byte in a chunk fails it."""
    data = bytearray(factory_log.read_bytes())
    log = SessionLog(factory_log)
    at = log._chunks[1].offset + log._chunks[1].length // 2
    data[at] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    if not (TS_READER / "node_modules").is_dir():
        pytest.skip("tests/ts_reader/node_modules is absent: run `npm ci --prefix tests/ts_reader`")
    r = subprocess.run(
        ["node", str(TS_READER / "read.mjs"), str(bad)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 1 and "crc" in r.stderr.lower(), r.stderr


@pytest.mark.parametrize("sample", SAMPLE_PARAMS)
def test_rerun_reads_sample_log(sample, tmp_path):
    rerun_checks(sample, tmp_path)


@pytest.mark.parametrize("sample", SAMPLE_PARAMS)
def test_ts_reader_reads_sample_log(sample):
    check_ts(sample)
