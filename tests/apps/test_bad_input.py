"""Each kind of bad input gives one line naming what and where, and exit code 2.

Bad logs are built with the mcap library's own writer (as another tool would write
them), so that SessionWriter's checks do not stand in the way.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.writer import Writer
from mcap_protobuf.schema import build_file_descriptor_set

from mhri_replay.cli import main
from mhri_replay.core.constants import (
    METADATA_SESSION,
    TOPIC_ANNOTATIONS,
    TOPIC_EYE_CAMERA,
    TOPIC_SCENE_CAMERA,
    TOPIC_TRANSCRIPT,
)
from mhri_replay.logs.format import ANNOTATION_SCHEMA, UTTERANCE_SCHEMA, schema_bytes


def run_info(capsys, path) -> tuple[int, str, str]:
    rc = main(["info", str(path)])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_error(rc, err, path, *phrases):
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"error: {path}"), lines[0]
    assert "Traceback" not in err
    for p in phrases:
        assert p in lines[0], lines[0]


def foreign_log(
    path,
    made,
    *,
    skip=(),
    image=None,
    utterance=None,
    annotation=None,
    annotation_time=None,
    metadata=None,
):
    """Rewrite ``made`` with the bare mcap writer, changing one thing."""
    md = {**made.info.to_metadata(), **(metadata or {})}
    with open(path, "wb") as fh:
        _write_foreign(Writer(fh), made, md, skip, image, utterance, annotation, annotation_time)
    return path


def _write_foreign(w, made, md, skip, image, utterance, annotation, annotation_time):
    w.start(profile="mhri", library="another tool")
    w.add_metadata(METADATA_SESSION, md)
    img = w.register_schema(
        "foxglove.CompressedImage",
        "protobuf",
        build_file_descriptor_set(CompressedImage).SerializeToString(),
    )
    ch = {
        t: w.register_channel(t, "protobuf", img)
        for t in (TOPIC_SCENE_CAMERA, TOPIC_EYE_CAMERA)
        if t not in skip
    }
    if TOPIC_TRANSCRIPT not in skip:
        us = w.register_schema("mhri.Utterance", "jsonschema", schema_bytes(UTTERANCE_SCHEMA))
        ch[TOPIC_TRANSCRIPT] = w.register_channel(TOPIC_TRANSCRIPT, "json", us)
    an = w.register_schema("mhri.Annotation", "jsonschema", schema_bytes(ANNOTATION_SCHEMA))
    ch[TOPIC_ANNOTATIONS] = w.register_channel(TOPIC_ANNOTATIONS, "json", an)
    events = []
    for i, (cam, t, jpeg) in enumerate(made.frames):
        topic = {"scene": TOPIC_SCENE_CAMERA, "robot_eye": TOPIC_EYE_CAMERA}[cam]
        msg = CompressedImage(data=jpeg, format="jpeg")
        msg.timestamp.FromNanoseconds(t)
        data = image if (image is not None and i == 7) else msg.SerializeToString()
        events.append((t, topic, data))
    for k, u in enumerate(made.utterances):
        d = json.loads(u.to_json())
        if utterance is not None and k == 1:
            d = utterance(d)
        events.append((u.end_ns, TOPIC_TRANSCRIPT, json.dumps(d).encode()))
        a = json.loads(made.annotations[u.id].to_json())
        t = u.end_ns
        if annotation is not None and k == 1:
            a = annotation(a)
            t = annotation_time or t
        events.append((t, TOPIC_ANNOTATIONS, json.dumps(a).encode()))
    for t, topic, data in sorted(events, key=lambda e: e[0]):
        if topic in ch:
            w.add_message(ch[topic], log_time=t, publish_time=t, data=data)
    w.finish()


@pytest.fixture
def made(tmp_path, make_log):
    return make_log(tmp_path, seconds=4)


def test_foreign_log_without_changes_reads(tmp_path, made, capsys):
    p = foreign_log(tmp_path / "ok.mcap", made)
    rc, out, err = run_info(capsys, p)
    assert rc == 0 and err == "" and "utterances: 3 (3 annotated)" in out


def test_not_mcap(tmp_path, capsys):
    p = tmp_path / "notes.mcap"
    p.write_text("hello, this is not a recording\n")
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, "not an MCAP file")


def test_empty_file(tmp_path, capsys):
    p = tmp_path / "empty.mcap"
    p.write_bytes(b"")
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, "empty")


def test_missing_file_and_empty_folder(tmp_path, capsys):
    rc, _, err = run_info(capsys, tmp_path / "nope.mcap")
    assert_one_error(rc, err, tmp_path / "nope.mcap", "no such file")
    rc, _, err = run_info(capsys, tmp_path)
    assert_one_error(rc, err, tmp_path, "no .mcap files")


def test_truncated_before_first_chunk(tmp_path, made, capsys):
    p = tmp_path / "cut.mcap"
    p.write_bytes(made.path.read_bytes()[:300])
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, "no whole chunk")


def test_truncated_recording_reports_what_was_recovered(tmp_path, made, capsys):
    data = made.path.read_bytes()
    p = tmp_path / "cut.mcap"
    p.write_bytes(data[: len(data) * 2 // 3])
    rc, out, err = run_info(capsys, p)
    assert rc == 2 and "Traceback" not in err
    # The report of what was recovered, then one line on stderr saying what happened.
    assert "topics:" in out and "no usable summary" in out
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {p}: the recording is cut off")
    assert "recovered" in lines[0] and "%" in lines[0]


def test_missing_required_topic(tmp_path, made, capsys):
    p = foreign_log(tmp_path / "noeye.mcap", made, skip={TOPIC_EYE_CAMERA})
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, f"required topic {TOPIC_EYE_CAMERA} is missing")
    p = foreign_log(tmp_path / "notext.mcap", made, skip={TOPIC_TRANSCRIPT})
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, f"required topic {TOPIC_TRANSCRIPT} is missing")


def test_utterance_not_matching_its_schema(tmp_path, made, capsys):
    p = foreign_log(tmp_path / "u.mcap", made, utterance=lambda d: {**d, "text": 5})
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, f"topic {TOPIC_TRANSCRIPT} at", "mhri.Utterance", "text")
    p = foreign_log(
        tmp_path / "u2.mcap",
        made,
        utterance=lambda d: {k: v for k, v in d.items() if k != "source"},
    )
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, "'source' is a required property")


def test_image_not_matching_its_schema(tmp_path, made, capsys):
    p = foreign_log(tmp_path / "img.mcap", made, image=b"\xff\xfe\xfd garbage")
    rc, _, err = run_info(capsys, p)
    assert_one_error(
        rc,
        err,
        p,
        "foxglove.CompressedImage",
        f"topic {TOPIC_SCENE_CAMERA}" if made.frames[7][0] == "scene" else TOPIC_EYE_CAMERA,
    )


def test_annotation_names_unknown_participant(tmp_path, made, capsys):
    p = foreign_log(
        tmp_path / "who.mcap", made, annotation=lambda a: {**a, "listeners": ["A", "Z"]}
    )
    uid = made.utterances[1].id
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, f"utterance '{uid}'", "listener 'Z' is not a participant")


def test_annotation_outside_the_recording(tmp_path, made, capsys):
    late = made.frames[-1][1] + 60 * 10**9
    p = foreign_log(tmp_path / "late.mcap", made, annotation=lambda a: a, annotation_time=late)
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, "outside the recording")


def test_utterance_outside_the_recording(tmp_path, made, capsys):
    shift = 3600 * 10**9
    p = foreign_log(
        tmp_path / "shift.mcap",
        made,
        utterance=lambda d: {**d, "start_ns": d["start_ns"] + shift, "end_ns": d["end_ns"] + shift},
    )
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, "outside the recording's video", "time offset")


def test_wrong_schema_on_a_camera_topic(tmp_path, made, capsys):
    p = tmp_path / "json_cam.mcap"
    with open(p, "wb") as fh:
        w = Writer(fh)
        w.start()
        w.add_metadata(METADATA_SESSION, made.info.to_metadata())
        s = w.register_schema("foxglove.CompressedImage", "jsonschema", b"{}")
        for t in (TOPIC_SCENE_CAMERA, TOPIC_EYE_CAMERA, TOPIC_TRANSCRIPT):
            c = w.register_channel(t, "json", s)
            w.add_message(c, log_time=1, publish_time=1, data=b"{}")
        w.finish()
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, f"topic {TOPIC_SCENE_CAMERA} has schema")


def test_real_command_line(tmp_path, made):
    """Through the installed entry point, as a user runs it."""
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)
    for path, phrase in ((bad, "no whole chunk"), (made.path, None)):
        r = subprocess.run(
            [sys.executable, "-m", "mhri_replay", "info", str(path)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        if phrase is None:
            assert r.returncode == 0 and "participants:" in r.stdout, r.stderr
        else:
            assert r.returncode == 2 and phrase in r.stderr and "Traceback" not in r.stderr
            assert len(r.stderr.strip().splitlines()) == 1


def test_bad_session_metadata(tmp_path, made, capsys):
    p = foreign_log(
        tmp_path / "md.mcap",
        made,
        metadata={"participants": json.dumps([{"id": 5, "role": "human"}])},
    )
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, "metadata mhri.session", "'participants'", "0/id")
    p = foreign_log(tmp_path / "md2.mcap", made, metadata={"scenario": "party"})
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, "scenario 'party'")


def test_deeply_nested_json_message(tmp_path, made, capsys):
    p = foreign_log(tmp_path / "deep.mcap", made, utterance=lambda d: [[[[[[[[[[[]]]]]]]]]]])
    rc, _, err = run_info(capsys, p)
    assert_one_error(rc, err, p, "mhri.Utterance")


@pytest.mark.parametrize(
    "argv, nearest",
    [
        (["replays", "foo"], "'replay'"),
        (["evl", "corpus/"], "'eval'"),
        (["record", "imprt"], "'import'"),
        (["frobnicate"], "the commands: replay"),
    ],
)
def test_mistyped_command_suggests_the_command(tmp_path, monkeypatch, capsys, argv, nearest):
    """A bare word that is no command and no file is a mistyped command, not a missing
    log; a path (one that exists, or with a suffix or a separator) still means replay."""
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "no command" in err and nearest in err and "no such file" not in err, err
    assert "Traceback" not in err
    assert main(["replays.mcap"]) == 2  # a log's name: the replay says it is missing
    assert "no such file" in capsys.readouterr().err
