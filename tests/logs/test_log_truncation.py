"""A recording cut off at many points still yields every message of its whole chunks.

The expected messages are worked out independently of the reader: from the intact
file's chunk index (read with the mcap library) and the chunks' own records.
"""

from __future__ import annotations

import pytest
from mcap.reader import SeekingReader
from mcap.records import Message
from mcap.stream_reader import breakup_chunk

from mhri_replay.core.errors import LogError
from mhri_replay.logs.reader import SessionLog


def _chunk_messages(path):
    """[(chunk end offset, {(topic, log_time, data)})] from the mcap library's own index."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk

    out = []
    with open(path, "rb") as f:
        summary = SeekingReader(f).get_summary()
        topic = {cid: c.topic for cid, c in summary.channels.items()}
        for ci in summary.chunk_indexes:
            f.seek(ci.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(f))
            msgs = {
                (topic[r.channel_id], r.log_time, r.data)
                for r in breakup_chunk(chunk, validate_crc=True)
                if isinstance(r, Message)
            }
            out.append((ci.chunk_start_offset + ci.chunk_length, msgs))
    return out


def test_cut_at_many_points(tmp_path, make_log):
    made = make_log(tmp_path, seconds=5, fps=5, size=(32, 24))
    data = made.path.read_bytes()
    chunks = _chunk_messages(made.path)
    assert len(chunks) >= 4
    cut = tmp_path / "cut.mcap"
    step = 37
    checked = recovered = 0
    for n in [*range(1, len(data), step), len(data) - 1]:
        cut.write_bytes(data[:n])
        expected = set().union(*(m for end, m in chunks if end <= n))
        if not expected:
            with pytest.raises(LogError):
                SessionLog(cut)
            continue
        log = SessionLog(cut)
        got = [(m.topic, m.log_time_ns, m.data) for m in log.messages()]
        assert len(got) == len(set(got))
        assert set(got) == expected, f"cut at {n} of {len(data)}"
        assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)
        assert log.recovery is not None and log.recovery.messages == len(expected)
        assert len(log.warnings) == 1 and "no usable summary" in log.warnings[0]
        assert f"of {len(data[:n])} bytes" in log.warnings[0]
        whole = max(end for end, m in chunks if end <= n)
        assert log.recovery.bytes_read >= whole
        checked += 1
        recovered += len(got)
    assert checked > 50 and recovered > 0


def test_cut_inside_the_summary_keeps_all_messages(tmp_path, make_log):
    made = make_log(tmp_path, seconds=3)
    data = made.path.read_bytes()
    all_msgs = set().union(*(m for _, m in _chunk_messages(made.path)))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:-20])
    log = SessionLog(cut)
    assert log.recovery.complete and not log.truncated
    assert {(m.topic, m.log_time_ns, m.data) for m in log.messages()} == all_msgs
    assert log.utterances == made.utterances


def test_windows_and_labels_of_a_cut_log(tmp_path, make_log):
    made = make_log(tmp_path, seconds=6)
    data = made.path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    log = SessionLog(cut)
    assert log.truncated and 0 < log.duration_s < 6
    utts = log.utterances
    assert utts == [u for u in made.utterances if u.id in {x.id for x in utts}]
    assert all(w.frames["scene"] for w in log.windows())
