"""`mhri-replay record import --bag`: real rosbag2 recordings, and bags written by
rosbags' own writers from the repository's real files (tests/bag_factory.py) in ROS 2
MCAP, ROS 2 SQLite3 and ROS 1 form; each imports, replays and reads back equal. Bad bags
are one line and exit status 2, with nothing written.

Expectations come from the sources, read here without rosbags where that is simple:
the real talker bags through the mcap library and sqlite3."""

from __future__ import annotations

import csv
import shutil
import sqlite3
from pathlib import Path

import bag_factory as bags
import cv2
import numpy as np
import pytest
from bag_factory import NS, T0, BagWriter, real_session, write_bag
from foxglove_schemas_protobuf.RawAudio_pb2 import RawAudio

from mhri_replay.cli import main
from mhri_replay.core.constants import TOPIC_AUDIO
from mhri_replay.logs.reader import SessionLog

ROS2 = bags.REAL / "ros2"
FORMS = {
    "ros2-mcap": ("mcap", "session_mcap"),
    "ros2-sqlite3": ("sqlite3", "session_db3"),
    "ros1": ("ros1", "session.bag"),
}


def talker_strings_mcap() -> list[tuple[int, str]]:
    """(log time, text) of /topic in the real MCAP bag, read with the mcap library."""
    from mcap.reader import make_reader

    with (ROS2 / "talker_mcap" / "talker.mcap").open("rb") as f:
        return [
            (m.log_time, _cdr_string(m.data))
            for _, ch, m in make_reader(f).iter_messages(topics=["/topic"])
        ]


def talker_strings_db3() -> list[tuple[int, str]]:
    con = sqlite3.connect(ROS2 / "talker_sqlite3" / "talker.db3")
    rows = con.execute(
        "SELECT m.timestamp, m.data FROM messages m JOIN topics t "
        "ON m.topic_id = t.id WHERE t.name = '/topic' ORDER BY m.timestamp"
    )
    return [(t, _cdr_string(bytes(d))) for t, d in rows]


def _cdr_string(data: bytes) -> str:
    # 4 bytes of encapsulation, a uint32 length (with the NUL), the bytes
    n = int.from_bytes(data[4:8], "little")
    return data[8 : 8 + n - 1].decode()


@pytest.mark.parametrize(
    "path",
    [
        ROS2 / "talker_mcap",
        ROS2 / "talker_mcap" / "talker.mcap",
        ROS2 / "talker_sqlite3",
        ROS2 / "talker_sqlite3" / "talker.db3",
    ],
    ids=["mcap-folder", "mcap-file", "sqlite3-folder", "db3-file"],
)
def test_real_rosbag2_strings_import_at_their_receive_times(tmp_path: Path, path: Path) -> None:
    out = tmp_path / "talker.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "--bag",
                str(path),
                "--speech-topic",
                "/topic",
                "--blank-video",
                "64x48@10",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    want = talker_strings_mcap() if "mcap" in str(path) else talker_strings_db3()
    assert len(want) == 10 and want[0][1] == "Hello, world! 0"
    log = SessionLog(out)
    utts = log.utterances
    assert [(u.start_ns, u.end_ns, u.text) for u in utts] == [(t, t, s) for t, s in want]
    assert all(u.speaker is None and u.source == "manual" for u in utts)
    assert log.info.extra["t0_ns"] == 1585866235112411371  # the bag's start (metadata.yaml)
    assert log.info.extra["bag"]["speech"] == ["/topic"]


@pytest.fixture(scope="module")
def imported(tmp_path_factory) -> dict[str, tuple[Path, Path]]:
    """Each form of the real session written as a bag and imported: {form: (bag, log)}."""
    folder = tmp_path_factory.mktemp("bags")
    people = folder / "people.csv"
    people.write_text(bags.PEOPLE)
    out = {}
    for form, (kind, name) in FORMS.items():
        # ROS 2: the eye as raw bgr8 Image; ROS 1: both compressed, the audio unstamped
        bag = write_bag(folder / name, kind, raw_eye=kind != "ros1", stamped_audio=kind == "mcap")
        log = folder / f"{form}.mcap"
        assert main(["record", "import", "--bag", str(bag), "-p", str(people), "-o", str(log)]) == 0
        out[form] = (bag, log)
    return out


@pytest.mark.parametrize("form", FORMS)
def test_bag_frames_audio_speech_and_faces_read_back_equal(imported, form: str) -> None:
    s = real_session()
    log = SessionLog(imported[form][1])
    assert log.info.extra["t0_ns"] == T0
    frames = {"scene": [], "robot_eye": []}
    for f in log.frames():
        frames[f.camera].append((f.t_ns, f.data))
    # the scene's JPEGs byte for byte, at their header stamps
    assert frames["scene"] == list(zip(s.times, s.jpegs, strict=True))
    raw = form != "ros1"
    eye = (
        [cv2.imencode(".jpg", fr, [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes() for fr in s.frames]
        if raw
        else s.jpegs
    )
    assert frames["robot_eye"] == list(zip(s.times, eye, strict=True))
    cams = {c.name: c for c in log.info.cameras}
    assert (cams["robot_eye"].width, cams["robot_eye"].height) == (480, 270)
    assert cams["scene"].fps == pytest.approx(12.5)
    # every audio sample, each block at its first sample's time
    blocks = []
    for m in log.messages([TOPIC_AUDIO]):
        a = RawAudio()
        a.ParseFromString(m.data)
        assert (a.sample_rate, a.number_of_channels, a.format) == (16000, 1, "pcm-s16")
        blocks.append((m.log_time_ns, a.data))
    assert b"".join(d for _, d in blocks) == s.pcm.tobytes()
    assert [t for t, _ in blocks] == [
        T0 + round(k * NS / 16000) for k in range(0, len(s.pcm), bags.BLOCK)
    ]
    # the LiveSpeech finals: the voice's person, from its first incremental to its final
    who = {"Diane": "A", "Sheila": "B"}
    assert [
        (u.speaker, u.start_ns, u.end_ns, u.text, u.source, u.confidence) for u in log.utterances
    ] == [
        (who[w], T0 + round(a * NS), T0 + round(b * NS), text, "asr", 0.9)
        for w, a, b, text in s.utterances
    ]
    assert {u.speaker for u in log.utterances} == {"A", "B"}
    # the ROS4HRI boxes on the eye camera: face id -> track, its alias -> participant
    faces = [(t, boxes) for cam, t, boxes in log.faces(["robot_eye"])]
    assert [t for t, _ in faces] == s.times
    for (_, got), want in zip(faces, s.boxes, strict=True):
        got = sorted(got, key=lambda b: b.x)
        assert [(b.track, b.participant) for b in got] == [(1, "A"), (2, "B")]
        assert np.allclose([(b.x, b.y, b.w, b.h, b.score) for b in got], want, atol=1e-3)
    assert log.info.extra["bag"]["faces"] == {"1": "f4h2a", "2": "fz9c1"}
    # the scene camera, with no ROS4HRI boxes, went through the faces pass
    assert any(boxes for _, _, boxes in log.faces(["scene"]))


@pytest.mark.parametrize("form", FORMS)
def test_bag_log_replays(imported, form: str, tmp_path: Path) -> None:
    from readback import read_rrd

    rrd = tmp_path / "replay.rrd"
    assert main(["replay", str(imported[form][1]), "--save", str(rrd)]) == 0
    rows = read_rrd(rrd)  # Rerun's own reader
    texts = " ".join(rows["/transcript"]["TextLog:text"].astype(str))
    assert all(text in texts for _, _, _, text in real_session().utterances)
    faces = rows["/cameras/robot_eye/faces"]
    if "Clear:is_recursive" in faces:  # the camera cleared one frame after its last
        faces = faces[faces["Clear:is_recursive"].isna()]
    assert len(faces) == len(real_session().times)
    assert {"/cameras/scene", "/cameras/robot_eye", "/audio"} <= set(rows)


def test_info_names_a_bag_and_prints_its_import_line(imported, capsys) -> None:
    bag = imported["ros2-mcap"][0]
    assert main(["info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "ROS 2 bag (MCAP storage)" in out
    assert "/head_front_camera/rgb/image_raw" in out and "sensor_msgs/Image" in out
    assert "/humans/voices/v7kd2/speech" in out and "hri_msgs/LiveSpeech" in out
    line = next(x.strip() for x in out.splitlines() if "record import --bag" in x)
    assert f"--bag {bag}" in line and "--scene-topic /scene_camera/image/compressed" in line
    # the printed line imports it
    args = line.split()[1:]
    out_log = bag.parent / "from_info.mcap"
    args[args.index("-o") + 1] = str(out_log)
    assert main(args) == 0 and len(SessionLog(out_log).utterances) == 5
    capsys.readouterr()
    assert main(["info", "--json", str(ROS2 / "talker_sqlite3")]) == 0
    import json

    rep = json.loads(capsys.readouterr().out)[0]
    assert rep["kind"] == "ROS 2 bag (SQLite3 storage)"
    assert {"topic": "/topic", "type": "std_msgs/String", "count": 10} in rep["topics"]
    assert "--speech-topic /topic" in rep["import"] and "--blank-video" in rep["import"]
    # a bag given where a log is wanted says what to do
    for given in (imported["ros1"][0], next(imported["ros2-mcap"][0].glob("*.mcap"))):
        assert main(["replay", str(given), "--save", str(bag.parent / "x.rrd")]) == 2
        assert "a ROS bag, not a session log" in capsys.readouterr().err


# --- bad bags: one line, exit 2, nothing written ----------------------------------------------
def _tiny_bag(
    path: Path, form: str, eye: dict | None = None, msgdef: str | None = None, first: int = 0
) -> Path:
    """Two frames of an eye camera whose Image fields ``eye`` overrides (from frame
    ``first``: 1 leaves the first frame good, the fault further on)."""
    w = BagWriter(path, form)
    for k in range(2):
        t = T0 + k * NS // 10
        fields = {
            "header": w.header(t, "eye"),
            "height": 4,
            "width": 4,
            "encoding": "bgr8",
            "is_bigendian": 0,
            "step": 12,
            "data": np.zeros(48, np.uint8),
            **((eye or {}) if k >= first else {}),
        }
        w.write(
            "/eye/image_raw",
            "sensor_msgs/msg/Image",
            t,
            w.msg("sensor_msgs/msg/Image", **fields),
            msgdef=msgdef,
        )
    w.close()
    return path


def _refused(args: list[str], out: Path, capsys, *words: str) -> str:
    assert main([*args, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    for word in words:
        assert word in err, err
    assert not [p.name for p in out.parent.iterdir() if out.stem in p.name]  # no temp either
    return err


def test_bad_bags_are_one_line_and_nothing_is_written(imported, tmp_path: Path, capsys) -> None:
    bag = imported["ros2-mcap"][0]
    out = tmp_path / "out.mcap"
    base = ["record", "import", "--blank-video", "64x48@10", "--bag"]
    # a topic asked for that the bag does not have
    _refused(
        [*base, str(bag), "--scene-topic", "/nope"],
        out,
        capsys,
        "no topic '/nope'",
        "/scene_camera/image/compressed",
    )
    # a topic whose type does not match
    _refused(
        [*base, str(bag), "--speech-topic", bags.SCENE],
        out,
        capsys,
        "holds sensor_msgs/CompressedImage, not hri_msgs/LiveSpeech or std_msgs/String",
    )
    # an unknown image encoding
    yuv = _tiny_bag(
        tmp_path / "yuv", "mcap", {"encoding": "yuv422", "step": 8, "data": np.zeros(32, np.uint8)}
    )
    _refused([*base, str(yuv)], out, capsys, "unknown image encoding 'yuv422'")
    # ... also when the first frame was good: found as the log is written, nothing kept
    late = _tiny_bag(tmp_path / "late.bag", "ros1", {"data": np.zeros(20, np.uint8)}, first=1)
    _refused([*base, str(late)], out, capsys, "4x4 bgr8 image of 20 bytes")
    # sizes past the log format's limits, refused before any pixel is allocated
    huge = _tiny_bag(
        tmp_path / "huge.bag", "ros1", {"width": 100_000, "height": 1, "step": 300_000}
    )
    _refused([*base, str(huge)], out, capsys, "100000x1", "8192")
    # an MCAP chunk that claims a terabyte uncompressed: refused before rosbags inflates it
    bomb = tmp_path / "bomb.mcap"
    data = bytearray(next(imported["ros2-mcap"][0].glob("*.mcap")).read_bytes())
    pos = 8
    while data[pos] != 0x06:  # the first chunk record
        pos += 9 + int.from_bytes(data[pos + 1 : pos + 9], "little")
    data[pos + 9 + 16 : pos + 9 + 24] = (1 << 40).to_bytes(8, "little")
    bomb.write_bytes(data)
    _refused([*base, str(bomb)], out, capsys, "claims 1,099,511,627,776 bytes uncompressed")
    # ... and a ROS 1 chunk (its header's size field)
    bomb1 = tmp_path / "bomb.bag"
    data = bytearray(imported["ros1"][0].read_bytes())
    at = data.index(b"\x04\x00\x00\x00op=\x05")  # the first chunk's header
    size_at = data.index(b"size=", at) + 5
    data[size_at : size_at + 4] = (0xFFFFFFFF).to_bytes(4, "little")
    bomb1.write_bytes(data)
    _refused([*base, str(bomb1)], out, capsys, "claims 4,294,967,295 bytes uncompressed")
    # a definition that does not parse
    bad_def = _tiny_bag(tmp_path / "bad_def", "mcap", msgdef="this is ### not a definition")
    _refused([*base, str(bad_def)], out, capsys, "the bag cannot be read")
    # truncated files, in each storage
    for name, src in (
        ("cut.bag", imported["ros1"][0]),
        ("cut.mcap", next(imported["ros2-mcap"][0].glob("*.mcap"))),
        ("cut.db3", next(imported["ros2-sqlite3"][0].glob("*.db3"))),
    ):
        cut = tmp_path / name
        cut.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
        _refused([*base, str(cut)], out, capsys, "the bag cannot be read", "cut off")
    # a folder whose metadata names files that are not there
    folder = tmp_path / "lost"
    folder.mkdir()
    shutil.copy(ROS2 / "talker_mcap" / "metadata.yaml", folder)
    _refused(
        [*base, str(folder), "--speech-topic", "/topic"],
        out,
        capsys,
        "names files that are not there: talker.mcap",
    )
    # a camera missing, no placeholder asked
    _refused(
        ["record", "import", "--bag", str(ROS2 / "talker_mcap"), "--speech-topic", "/topic"],
        out,
        capsys,
        "no scene camera video",
        "--blank-video",
    )


def test_bag_with_annotations_and_a_wav_beside_it(imported, tmp_path: Path) -> None:
    """-a as for any import (a Table III CSV linked by index to the bag's speech); --audio
    a WAV recorded beside the bag, its zero at the bag's start; evaluated as any log."""
    import wave

    s = real_session()
    bag = imported["ros1"][0]
    people = tmp_path / "people.csv"
    people.write_text(bags.PEOPLE)
    who = {"Diane": "A", "Sheila": "B"}
    table = tmp_path / "table3.csv"
    with table.open("w", newline="") as f:
        rows = csv.writer(f)
        rows.writerow(["index", "content", "speaker", "listeners", "gaze", "respond"])
        for k, (w, _, _, text) in enumerate(s.utterances, start=1):
            rows.writerow(
                [k, text, who[w], "B" if who[w] == "A" else "A", "robot", "A" if k == 5 else "no"]
            )
    wav = tmp_path / "mic.wav"
    with wave.open(str(wav), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(16000)
        w.writeframes(s.pcm[::-1].tobytes())  # not the bag's audio: which one was taken shows
    out = tmp_path / "annotated.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "--bag",
                str(bag),
                "-p",
                str(people),
                "-a",
                str(table),
                "--audio",
                str(wav),
                "--no-faces",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    log = SessionLog(out)
    anns = log.annotations
    assert len(anns) == 5 and [anns[u.id].respond_to for u in log.utterances][-1] == ("A",)
    pcm = b"".join(RawAudio.FromString(m.data).data for m in log.messages([TOPIC_AUDIO]))
    assert pcm == s.pcm[::-1].tobytes()
    assert next(log.messages([TOPIC_AUDIO])).log_time_ns == T0
    assert main(["eval", str(out), "--model", "rule:gaze"]) == 0


def test_cameras_are_guessed_from_their_names_and_said_why() -> None:
    from mhri_replay.recorders.formats.bag import BagOptions, BagPlan, BagTopic, guess_cameras

    def guess(*topics: tuple[str, str], **asked: str) -> dict[str, tuple[str, str]]:
        plan = BagPlan(Path("b"), "", 0, 0, [BagTopic(t, m, 5) for t, m in topics])
        return {
            c: (t.topic, why)
            for c, (t, why) in guess_cameras(plan, BagOptions(Path("b"), **asked)).items()
        }

    raw, jpeg = "sensor_msgs/Image", "sensor_msgs/CompressedImage"
    # a camera's raw and compressed topics count once (the compressed); depth is left out
    g = guess(
        ("/xtion/rgb/image_raw", raw),
        ("/xtion/rgb/image_raw/compressed", jpeg),
        ("/xtion/depth/image_raw", raw),
        ("/room/cam/image", raw),
    )
    assert g == {
        "scene": ("/room/cam/image", "its name says scene"),
        "robot_eye": ("/xtion/rgb/image_raw/compressed", "its name says robot_eye"),
    }
    # one image topic: the robot's own camera
    assert guess(("/cam/image", raw))["robot_eye"][0] == "/cam/image"
    assert "scene" not in guess(("/cam/image", raw))
    # names that tell nothing: name order, and the options named
    g = guess(("/b/image", jpeg), ("/a/image", jpeg))
    assert g["scene"][0] == "/a/image" and g["robot_eye"][0] == "/b/image"
    assert "--scene-topic" in g["scene"][1]
    # asked topics win; the other is guessed around them
    g = guess(("/head/image", jpeg), ("/wall/image", jpeg), eye_topic="/wall/image")
    assert g == {
        "robot_eye": ("/wall/image", "asked with --eye-topic"),
        "scene": ("/head/image", "the one image topic left"),
    }


@pytest.mark.parametrize(
    "encoding", ["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "mono16", "8UC3", "16UC1"]
)
def test_raw_image_encodings_become_the_jpeg_of_their_pixels(encoding: str) -> None:
    from types import SimpleNamespace

    from mhri_replay.recorders.formats.bag_messages import RAW_ENCODINGS, jpeg_of, raw_size

    bgr = real_session().frames[0][:64, :96]  # (H, W, 3) of the real clip
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    px = {
        "rgb8": bgr[:, :, ::-1],
        "bgr8": bgr,
        "8UC3": bgr,
        "mono8": gray,
        "rgba8": cv2.cvtColor(bgr, cv2.COLOR_BGR2RGBA),
        "bgra8": cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA),
        "mono16": gray.astype("<u2") << 8,
        "16UC1": gray.astype("<u2") << 8,
    }[encoding]
    channels, width, _ = RAW_ENCODINGS[encoding]
    step = 96 * channels * width + 4  # rows padded, as drivers do
    rows = np.zeros((64, step), np.uint8)
    rows[:, : 96 * channels * width] = np.ascontiguousarray(px).view(np.uint8).reshape(64, -1)
    msg = SimpleNamespace(
        width=96, height=64, step=step, encoding=encoding, is_bigendian=0, data=rows.reshape(-1)
    )
    assert raw_size(msg, "t") == (96, 64)
    want = bgr if channels >= 3 else cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    assert (
        jpeg_of(encoding, msg, None, 80)
        == cv2.imencode(".jpg", np.ascontiguousarray(want), [cv2.IMWRITE_JPEG_QUALITY, 80])[
            1
        ].tobytes()
    )


@pytest.mark.parametrize("fmt", [8, 1], ids=["paInt16", "paFloat32"])
def test_audio_stamped_of_the_ros2_audio_common(tmp_path: Path, fmt: int) -> None:
    """audio_common's ROS 2 AudioStamped: the samples in a typed array, the format (PyAudio's
    constants), rate and channels in every message; a String topic as the speech."""
    s = real_session()
    pcm = s.pcm[:16000]
    w = BagWriter(tmp_path / "v2", "mcap", audio_v2=True)
    for k in range(0, len(pcm), bags.BLOCK):
        block = pcm[k : k + bags.BLOCK]
        t = T0 + round(k * NS / 16000)
        data = (
            {"int16_data": block}
            if fmt == 8
            else {"float32_data": (block / 32768.0).astype(np.float32)}
        )
        arrays = {
            f: np.zeros(0, d)
            for f, d in (
                ("float32_data", np.float32),
                ("int32_data", np.int32),
                ("int16_data", np.int16),
                ("int8_data", np.int8),
                ("uint8_data", np.uint8),
            )
        }
        audio = w.msg(
            "audio_common_msgs/msg/Audio",
            info=w.msg(
                "audio_common_msgs/msg/AudioInfo",
                format=fmt,
                channels=1,
                rate=16000,
                chunk=len(block),
            ),
            audio_data=w.msg("audio_common_msgs/msg/AudioData", **{**arrays, **data}),
        )
        w.write(
            "/audio",
            "audio_common_msgs/msg/AudioStamped",
            t,
            w.msg("audio_common_msgs/msg/AudioStamped", header=w.header(t), audio=audio),
        )
    w.write(
        "/said",
        "std_msgs/msg/String",
        T0 + NS // 2,
        w.msg("std_msgs/msg/String", data="one second of the sample"),
    )
    w.close()
    out = tmp_path / "v2.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "--bag",
                str(tmp_path / "v2"),
                "--speech-topic",
                "/said",
                "--blank-video",
                "64x48@10",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    log = SessionLog(out)
    got = np.frombuffer(
        b"".join(RawAudio.FromString(m.data).data for m in log.messages([TOPIC_AUDIO])), "<i2"
    )
    if fmt == 8:  # the samples as they were
        assert np.array_equal(got, pcm)
    else:  # float in [-1, 1] scaled by 32767: within one step of the int16 it came from
        assert len(got) == len(pcm) and np.abs(got.astype(int) - pcm.astype(int)).max() <= 1
    assert [u.text for u in log.utterances] == ["one second of the sample"]


def test_a_sqlite3_bag_without_definitions_reads_with_the_standard_types(tmp_path: Path) -> None:
    """Bags before ROS 2 Iron store no message definitions: the real talker bag with its
    definitions deleted reads with ROS 2's standard types (rosbags' typestore)."""
    folder = tmp_path / "talker"
    shutil.copytree(ROS2 / "talker_sqlite3", folder)
    (folder / "talker.db3").chmod(0o644)
    con = sqlite3.connect(folder / "talker.db3")
    con.execute("DELETE FROM message_definitions")
    con.commit()
    con.close()
    out = tmp_path / "talker.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "--bag",
                str(folder),
                "--speech-topic",
                "/topic",
                "--blank-video",
                "64x48@10",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert [u.text for u in SessionLog(out).utterances] == [s for _, s in talker_strings_db3()]
