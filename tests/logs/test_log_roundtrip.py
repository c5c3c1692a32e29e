"""A synthetic session written with SessionWriter and read back field by field."""

from __future__ import annotations

from foxglove_schemas_protobuf.RawAudio_pb2 import RawAudio

from mhri_replay.core.constants import (
    TOPIC_ANNOTATIONS,
    TOPIC_AUDIO,
    TOPIC_EYE_CAMERA,
    TOPIC_SCENE_CAMERA,
    TOPIC_TRANSCRIPT,
)
from mhri_replay.logs.format import SessionInfo
from mhri_replay.logs.reader import SessionLog
from mhri_replay.logs.writer import SessionWriter


def test_roundtrip_field_by_field(tmp_path, make_log):
    made = make_log(tmp_path, seconds=4, fps=10, audio=True)
    log = SessionLog(made.path)
    assert log.warnings == [] and not log.truncated and log.recovery is None
    assert log.info == made.info and log.info.extra == made.info.extra
    assert [p.position for p in log.info.participants] == [
        p.position for p in made.info.participants
    ]

    frames = [(f.camera, f.t_ns, f.data, f.format) for f in log.frames()]
    assert frames == [(c, t, j, "jpeg") for c, t, j in made.frames]
    assert [f.camera for f in log.frames(["robot_eye"])] == ["robot_eye"] * (len(frames) // 2)

    utts, anns = log.labels()
    assert utts == made.utterances
    assert [u.confidence for u in utts] == [u.confidence for u in made.utterances]
    assert anns == made.annotations
    assert all(anns[k].extra == made.annotations[k].extra for k in anns)

    audio = []
    for m in log.messages([TOPIC_AUDIO]):
        a = RawAudio()
        a.ParseFromString(m.data)
        assert (a.format, a.sample_rate, a.number_of_channels) == ("pcm-s16", 16000, 1)
        assert a.timestamp.ToNanoseconds() == m.log_time_ns
        audio.append((m.log_time_ns, a.data))
    assert audio == made.audio

    counts = {t: s.count for t, s in log.topics.items()}
    assert counts == {
        TOPIC_SCENE_CAMERA: 40,
        TOPIC_EYE_CAMERA: 40,
        TOPIC_AUDIO: 40,
        TOPIC_TRANSCRIPT: len(utts),
        TOPIC_ANNOTATIONS: len(utts),
    }
    assert log.start_ns == made.frames[0][1]
    assert log.end_ns == max(made.frames[-1][1], made.audio[-1][0], utts[-1].end_ns)
    assert log.topics[TOPIC_SCENE_CAMERA].rate_hz == 10.0


def test_messages_in_time_order_and_filtered(tmp_path, make_log):
    made = make_log(tmp_path, seconds=5, fps=8, audio=True)
    log = SessionLog(made.path)
    times = [m.log_time_ns for m in log.messages()]
    assert times == sorted(times) and len(times) == sum(s.count for s in log.topics.values())
    only = list(log.messages([TOPIC_TRANSCRIPT]))
    assert {m.topic for m in only} == {TOPIC_TRANSCRIPT} and len(only) == len(made.utterances)


def test_windows_hold_the_frames_of_each_utterance(tmp_path, make_log):
    made = make_log(tmp_path, seconds=6, fps=10, utterance_s=0.9)
    log = SessionLog(made.path)
    windows = list(log.windows())
    assert [w.index for w in windows] == list(range(len(made.utterances)))
    for w in windows:
        u = w.utterance
        assert u == made.utterances[w.index]
        assert w.annotation == made.annotations[u.id]
        for cam in ("scene", "robot_eye"):
            expected = [
                (t, j) for c, t, j in made.frames if c == cam and u.start_ns <= t <= u.end_ns
            ]
            assert [(f.t_ns, f.data) for f in w.frames[cam]] == expected and expected


def test_labels_written_after_the_video_are_merged_in_time_order(tmp_path, make_log):
    """A writer that logs the transcript last gives chunks that overlap in time;
    the reader still yields every message in log-time order."""
    made = make_log(tmp_path, seconds=4, annotate=False)
    path = tmp_path / "late_labels.mcap"
    log0 = SessionLog(made.path)
    with SessionWriter(path, made.info) as w:
        for c, t, j in made.frames:
            w.write_image(c, t, j)
        w.write_labels(made.utterances, made.annotations)
    log = SessionLog(path)
    msgs = list(log.messages())
    assert [m.log_time_ns for m in msgs] == sorted(m.log_time_ns for m in msgs)
    assert len(msgs) == sum(s.count for s in log0.topics.values())
    assert log.utterances == made.utterances
    assert [w.utterance.id for w in log.windows()] == [u.id for u in made.utterances]


def test_metadata_roundtrip_keeps_every_field(tmp_path, make_log):
    made = make_log(tmp_path, seconds=2)
    md = made.info.to_metadata()
    back = SessionInfo.from_metadata(md, "x")
    assert back == made.info and back.cameras == made.info.cameras
    assert SessionLog(made.path).info.cameras[0].fx == made.info.cameras[0].fx


def test_the_format_page_matches_the_code(repo):
    """docs/log-format.md gives the JSON schemas in full and a metadata example; both
    must be what the code writes and reads."""
    import json
    import re

    from mhri_replay.logs.format import ANNOTATION_SCHEMA, CAPTURE_STATS_SCHEMA, UTTERANCE_SCHEMA

    page = (repo / "docs" / "log-format.md").read_text()
    blocks = [json.loads(b) for b in re.findall(r"```json\n(.*?)\n```", page, re.S)]
    titled = {b["title"]: b for b in blocks if "title" in b}
    assert titled == {
        "mhri.Utterance": UTTERANCE_SCHEMA,
        "mhri.Annotation": ANNOTATION_SCHEMA,
        "mhri.CaptureStats": CAPTURE_STATS_SCHEMA,
    }
    example = next(b for b in blocks if "session_id" in b)
    md = {k: v if isinstance(v, str) else json.dumps(v) for k, v in example.items()}
    info = SessionInfo.from_metadata(md, "docs/log-format.md")
    assert [p.id for p in info.participants] == ["A", "B", "robot"]
    assert set(md) == set(info.to_metadata())
