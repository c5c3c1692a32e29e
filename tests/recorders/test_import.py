"""`mhri-replay record import`: real files from other tools, every transcript format,
video re-encoding, and problem reports. Logs are written to tmp_path and read back
with the project's reader; expectations come from parsing the sources here, simply."""

from __future__ import annotations

import dataclasses
import json
import wave
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from mhri_replay.cli import main
from mhri_replay.core.vocabulary import GAZE_CONSISTENCY, GAZE_LOOK_WITHOUT_SPEAK
from mhri_replay.logs.reader import SessionLog
from mhri_replay.recorders.formats.problems import Problems
from mhri_replay.recorders.formats.transcripts import read_transcript
from mhri_replay.recorders.synth.stats import (
    MPGT_CONVERSATION,
    SessionSummary,
    conversation_stats,
)

REAL = Path(__file__).resolve().parents[1] / "data" / "real"
NS = 1_000_000_000


def rel(log: SessionLog, t_ns: int) -> float:
    return (t_ns - log.info.extra["t0_ns"]) / NS


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def make_video(path: Path, seconds: float, fps: float = 30.0, size=(64, 48)) -> Path:
    import cv2

    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    assert w.isOpened()
    for k in range(round(seconds * fps)):
        frame = np.full((size[1], size[0], 3), (k * 3) % 256, np.uint8)  # (H, W, 3)
        w.write(frame)
    w.release()
    return path


@pytest.fixture
def pair(tmp_path: Path) -> Path:
    write(
        tmp_path / "people.csv",
        "id,role,name,aliases\nA,human,Diane,speaker90\n"
        "B,human,Sheila,speaker91\nrobot,robot,Pepper,\n",
    )
    return tmp_path / "people.csv"


# --- real files ------------------------------------------------------------------------------
def test_rttm_with_stm_and_wav(tmp_path: Path, pair: Path) -> None:
    out = tmp_path / "sample.mcap"
    rc = main(
        [
            "record",
            "import",
            "-p",
            str(pair),
            "--blank-video",
            "32x24@5",
            "--audio",
            str(REAL / "pyannote_sample.wav"),
            "-t",
            str(REAL / "pyannote_sample.rttm"),
            "-t",
            str(REAL / "pyannote_sample.stm"),
            "-o",
            str(out),
        ]
    )
    assert rc == 0
    turns = [line.split() for line in (REAL / "pyannote_sample.rttm").read_text().splitlines()]
    words = [
        line.split(maxsplit=5) for line in (REAL / "pyannote_sample.stm").read_text().splitlines()
    ]
    log = SessionLog(out)
    utts = log.utterances
    assert len(utts) == len(turns) == 10
    who = {"speaker90": "A", "speaker91": "B", "Diane": "A", "Sheila": "B"}
    for u, t in zip(utts, sorted(turns, key=lambda t: float(t[3])), strict=True):
        assert u.speaker == who[t[7]]
        assert rel(log, u.start_ns) == pytest.approx(float(t[3]), abs=1e-6)
        assert rel(log, u.end_ns) == pytest.approx(float(t[3]) + float(t[4]), abs=1e-6)
    # Every STM segment's words land in one turn of the same speaker, in order.
    for w in words:
        holders = [u for u in utts if w[5] in u.text and u.speaker == who[w[2]]]
        assert holders, w
    assert sum(len(u.text.split()) for u in utts) == sum(len(w[5].split()) for w in words)
    assert [u.text for u in utts if u.start_ns == utts[7].start_ns] == [""]  # a backchannel
    # The audio: all 30 s, as 16 kHz PCM.
    with wave.open(str(REAL / "pyannote_sample.wav")) as wav:
        audio_s = wav.getnframes() / wav.getframerate()
    assert log.topics["/audio/mic"].count == round(audio_s / 0.1)
    assert log.info.extra["placeholder_video"] == ["robot_eye", "scene"]
    assert all("placeholder" in c.description for c in log.info.cameras)


def test_stm_alone(tmp_path: Path, pair: Path) -> None:
    out = tmp_path / "stm.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(pair),
                "--blank-video",
                "32x24@5",
                "-t",
                str(REAL / "pyannote_sample.stm"),
                "-o",
                str(out),
            ]
        )
        == 0
    )
    rows = [
        line.split(maxsplit=5) for line in (REAL / "pyannote_sample.stm").read_text().splitlines()
    ]
    log = SessionLog(out)
    assert [(u.speaker, u.text) for u in log.utterances] == [
        ({"Diane": "A", "Sheila": "B"}[r[2]], r[5]) for r in rows
    ]
    assert [round(rel(log, u.start_ns), 3) for u in log.utterances] == [float(r[3]) for r in rows]


def eaf_expectations() -> tuple[list[tuple[str, float, float, str]], dict[tuple[str, float], str]]:
    """(speaker, start, end, text) of every transcription annotation, and the xds code by
    (speaker, start), straight from the XML."""
    root = ET.parse(REAL / "childproject_example.eaf").getroot()
    slots = {s.get("TIME_SLOT_ID"): int(s.get("TIME_VALUE")) / 1000 for s in root.iter("TIME_SLOT")}
    utts, by_id = [], {}
    for tier in root.iter("TIER"):
        if tier.get("LINGUISTIC_TYPE_REF") != "transcription":
            continue
        for a in tier.iter("ALIGNABLE_ANNOTATION"):
            row = (
                tier.get("TIER_ID"),
                slots[a.get("TIME_SLOT_REF1")],
                slots[a.get("TIME_SLOT_REF2")],
                a.findtext("ANNOTATION_VALUE").strip(),
            )
            utts.append(row)
            by_id[a.get("ANNOTATION_ID")] = row
    codes = {}
    for tier in root.iter("TIER"):
        if tier.get("TIER_ID", "").startswith("xds@"):
            for a in tier.iter("REF_ANNOTATION"):
                spk, start, _, _ = by_id[a.get("ANNOTATION_REF")]
                codes[(spk, start)] = a.findtext("ANNOTATION_VALUE")
    return utts, codes


@pytest.fixture
def kids(tmp_path: Path) -> Path:
    rows = "".join(f"{s},human,{s}\n" for s in ("CHI", "FA1", "FA2", "UC1", "UC2", "UC3"))
    return write(tmp_path / "kids.csv", "id,role,name\n" + rows)


def test_elan_with_addressee_tiers(tmp_path: Path, kids: Path) -> None:
    out = tmp_path / "eaf.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(kids),
                "--blank-video",
                "16x16@1",
                "-a",
                str(REAL / "childproject_example.eaf"),
                "-o",
                str(out),
            ]
        )
        == 0
    )
    expected, codes = eaf_expectations()
    log = SessionLog(out)
    utts, anns = log.labels()
    assert len(utts) == len(expected) == 296
    got = sorted(
        (u.speaker, round(rel(log, u.start_ns), 3), round(rel(log, u.end_ns), 3), u.text)
        for u in utts
    )
    assert got == sorted(expected)
    # The default mapping: C -> the child, A -> the adults but the speaker, U -> nobody.
    adults = {"FA1", "FA2"}
    meaning = {"C": lambda s: {"CHI"}, "A": lambda s: adults - {s}, "U": lambda s: set()}
    assert len(anns) == len(codes) == 162
    for u in utts:
        key = (u.speaker, round(rel(log, u.start_ns), 3))
        if key not in codes:
            assert u.id not in anns
            continue
        a = anns[u.id]
        assert set(a.listeners) == meaning[codes[key]](u.speaker), (u, a)
        assert a.extra["addressee_code"] == codes[key]
        assert a.extra["unannotated"] == ["gaze", "respond"]
        assert a.gaze_category is None and not a.respond


def test_tier_mapping_file_and_options(tmp_path: Path, kids: Path) -> None:
    mapping = write(
        tmp_path / "map.json",
        json.dumps(
            {
                "speaker_tiers": "(?P<speaker>FA1|UC2)",
                "addressee_codes": {"A": ["FA1"], "C": ["CHI"]},
            }
        ),
    )
    out = tmp_path / "m.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(kids),
                "--blank-video",
                "16x16@1",
                "-a",
                str(REAL / "childproject_example.eaf"),
                "--tier-mapping",
                str(mapping),
                "--addressee-code",
                "U=CHI;UC1",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    utts, anns = SessionLog(out).labels()
    assert {u.speaker for u in utts} == {"FA1", "UC2"} and len(utts) == 91 + 30
    by_code: dict[str, set] = {}
    for a in anns.values():
        by_code.setdefault(a.extra["addressee_code"], set()).add(a.listeners)
    assert by_code["U"] == {("CHI", "UC1")}
    assert by_code["A"] <= {("FA1",), ()}  # FA1's own adult-directed talk has no other adult


# --- video, annotations, every transcript format --------------------------------------------
VTT = """WEBVTT

00:00:00.200 --> 00:00:00.900
<v Diane>Hello robot</v>

00:00:01.000 --> 00:00:01.600
Pepper: Hi! What can I do for you?

00:00:01.700 --> 00:00:02.400
<v Sheila>Where is the lab?</v>
"""
TABLE = """index,content,speaker,listeners,gaze,respond
1,Hello robot,A,robot,robot,no
2,Hi! What can I do for you?,robot,A;B,A,no
3,Where is the lab?,B,robot,A,B
"""


def test_video_vtt_table(tmp_path: Path, pair: Path) -> None:
    scene = make_video(tmp_path / "scene.mp4", 3.0)
    eye = make_video(tmp_path / "eye.mp4", 3.0, size=(80, 60))
    out = tmp_path / "v.mcap"
    rc = main(
        [
            "record",
            "import",
            "-p",
            str(pair),
            "--scene",
            str(scene),
            "--eye",
            str(eye),
            "-t",
            str(write(tmp_path / "t.vtt", VTT)),
            "-a",
            str(write(tmp_path / "t.csv", TABLE)),
            "--offset",
            "eye=0.5",
            "--size",
            "32x24",
            "--fps",
            "15",
            "--quality",
            "70",
            "--start",
            "2024-05-01T10:00:00Z",
            "-o",
            str(out),
        ]
    )
    assert rc == 0
    log = SessionLog(out)
    t0 = log.info.extra["t0_ns"]
    assert t0 == 1714557600 * NS
    scene_t = [f.t_ns - t0 for f in log.frames(["scene"])]
    eye_t = [f.t_ns - t0 for f in log.frames(["robot_eye"])]
    assert len(scene_t) == len(eye_t) == 45  # 3 s at 15 of 30 fps
    assert scene_t[:2] == [0, round(2e9 / 30)] and eye_t[0] == NS // 2
    import cv2

    img = cv2.imdecode(np.frombuffer(next(log.frames(["scene"])).data, np.uint8), 1)
    assert img.shape == (24, 32, 3)
    utts, anns = log.labels()
    assert [(u.speaker, u.text) for u in utts] == [
        ("A", "Hello robot"),
        ("robot", "Hi! What can I do for you?"),
        ("B", "Where is the lab?"),
    ]
    assert rel(log, utts[0].start_ns) == pytest.approx(0.2)
    a = [anns[u.id] for u in utts]
    assert a[0].gaze_category == GAZE_CONSISTENCY and not a[0].respond
    assert a[1].gaze_category is None and a[1].listeners == ("A", "B")
    assert a[2].gaze_category == GAZE_LOOK_WITHOUT_SPEAK and a[2].respond_to == ("B",)


def test_transcript_formats(tmp_path: Path) -> None:
    srt = write(
        tmp_path / "a.srt",
        "1\n00:00:01,000 --> 00:00:02,500\nDiane: Hello there\n\n"
        "2\n00:00:03,000 --> 00:00:04,000\n<v Sheila>Hi</v>\n",
    )
    whisper = write(
        tmp_path / "w.json",
        json.dumps(
            {
                "text": "x",
                "segments": [
                    {"id": 0, "start": 0.5, "end": 1.25, "text": " Hello.", "avg_logprob": -0.1},
                    {"id": 1, "start": 1.5, "end": 2.0, "text": " Bye.", "speaker": "SPEAKER_01"},
                ],
            }
        ),
    )
    google = write(
        tmp_path / "g.json",
        json.dumps(
            {
                "results": [
                    {
                        "alternatives": [
                            {
                                "transcript": "hello there",
                                "words": [
                                    {"startTime": "0.100s", "endTime": "0.400s", "word": "hello"}
                                ],
                            }
                        ]
                    },
                    {
                        "alternatives": [
                            {
                                "transcript": "",
                                "words": [
                                    {
                                        "startTime": "0.100s",
                                        "endTime": "0.400s",
                                        "word": "hello",
                                        "speakerTag": 1,
                                    },
                                    {
                                        "startTime": "0.500s",
                                        "endTime": "0.900s",
                                        "word": "there",
                                        "speakerTag": 1,
                                    },
                                    {
                                        "startTime": "1.000s",
                                        "endTime": "1.300s",
                                        "word": "hi",
                                        "speakerTag": 2,
                                    },
                                    {
                                        "startTime": "3.000s",
                                        "endTime": "3.300s",
                                        "word": "again",
                                        "speakerTag": 2,
                                    },
                                ],
                            }
                        ]
                    },
                ]
            }
        ),
    )
    table = write(tmp_path / "c.csv", "start,end,speaker,text\n1.5,2,A,ok\n00:00:03.250,4,,hm\n")
    p = Problems()
    got = {
        f.name: [(s.start_s, s.end_s, s.speaker, s.text) for s in read_transcript(f, p)]
        for f in (srt, whisper, google, table)
    }
    assert not p, list(p)
    assert got["a.srt"] == [(1.0, 2.5, "Diane", "Hello there"), (3.0, 4.0, "Sheila", "Hi")]
    assert got["w.json"] == [(0.5, 1.25, None, "Hello."), (1.5, 2.0, "SPEAKER_01", "Bye.")]
    assert got["g.json"] == [
        (0.1, 0.9, "1", "hello there"),
        (1.0, 1.3, "2", "hi"),
        (3.0, 3.3, "2", "again"),
    ]
    assert got["c.csv"] == [(1.5, 2.0, "A", "ok"), (3.25, 4.0, None, "hm")]
    whisper_conf = read_transcript(whisper, p)[0].confidence
    assert whisper_conf == pytest.approx(np.exp(-0.1))


def test_problems_reported_together(tmp_path: Path, pair: Path, capsys) -> None:
    scene = make_video(tmp_path / "scene.mp4", 2.0)
    vtt = write(
        tmp_path / "bad.vtt",
        """WEBVTT

00:00:00.200 --> 00:00:00.900
<v Diane>Hello</v>

00:00:00.500 --> 00:00:00.800
<v Diane>Overlapping myself</v>

00:00:01.500 --> 00:00:01.000
<v Sheila>Backwards</v>

00:00:01.200 --> 00:00:01.400
<v Bob>Who am I</v>

00:00:05.000 --> 00:00:06.000
<v Sheila>After the video</v>
""",
    )
    table = write(tmp_path / "t.csv", "index,content,speaker,listeners,gaze\n1,Hello,A,B,B\n")
    out = tmp_path / "never.mcap"
    args = [
        "record",
        "import",
        "-p",
        str(pair),
        "--scene",
        str(scene),
        "--eye",
        str(scene),
        "-t",
        str(vtt),
        "-a",
        str(table),
        "-o",
        str(out),
    ]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob("*.partial"))
    assert "5 problems" in err
    for line, what in (
        (6, "overlaps the previous utterance of 'A'"),
        (9, "reversed"),
        (12, "unknown participant 'Bob'"),
        (15, "outside the video"),
    ):
        assert f"bad.vtt:{line}: " in err and what in err, (line, what, err)
    assert "t.csv:1: missing column respond" in err
    assert "Traceback" not in err
    # --force writes what is sound and says what it left out.
    assert main([*args, "--force"]) == 0
    log = SessionLog(out)
    assert [u.text for u in log.utterances] == ["Hello", "Overlapping myself"]
    assert len(log.info.extra["problems_ignored"]) == 5


def test_participant_list_problems(tmp_path: Path, capsys) -> None:
    people = write(
        tmp_path / "p.csv", "id,role,name\nA,human,Ann\nA,human,Again\nnone,human,No\nB,alien,Bee\n"
    )
    vtt = write(tmp_path / "t.vtt", "WEBVTT\n\n00:00:00.000 --> 00:00:01.000\n<v A>hi</v>\n")
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(people),
                "--blank-video",
                "16x16@1",
                "-t",
                str(vtt),
                "-o",
                str(tmp_path / "x.mcap"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "p.csv:3: 'A' already names a participant" in err
    assert "p.csv:4: participant id 'none' is reserved" in err
    assert "p.csv:5: participant 'B' has role 'alien'" in err


def test_needs_both_cameras(tmp_path: Path, pair: Path, capsys) -> None:
    vtt = write(tmp_path / "t.vtt", VTT)
    assert (
        main(["record", "import", "-p", str(pair), "-t", str(vtt), "-o", str(tmp_path / "x.mcap")])
        == 2
    )
    assert "--blank-video" in capsys.readouterr().err


def test_unreadable_video_stops_even_force(tmp_path: Path, pair: Path, capsys) -> None:
    bad = write(tmp_path / "bad.mp4", "not a video")
    out = tmp_path / "x.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(pair),
                "--scene",
                str(bad),
                "--blank-video",
                "16x16@1",
                "-t",
                str(write(tmp_path / "t.vtt", VTT)),
                "--force",
                "-o",
                str(out),
            ]
        )
        == 2
    )
    assert "OpenCV cannot open this video" in capsys.readouterr().err and not out.exists()


def test_asr_transcript_is_marked(tmp_path: Path, pair: Path) -> None:
    whisper = write(
        tmp_path / "w.json",
        json.dumps(
            {
                "segments": [
                    {
                        "start": 0.5,
                        "end": 1.0,
                        "text": " Hello.",
                        "avg_logprob": -0.2,
                        "speaker": "Diane",
                    }
                ]
            }
        ),
    )
    out = tmp_path / "w.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(pair),
                "--blank-video",
                "16x16@2",
                "-t",
                str(whisper),
                "-o",
                str(out),
            ]
        )
        == 0
    )
    (u,) = SessionLog(out).utterances
    assert (u.speaker, u.text, u.source) == ("A", "Hello.", "asr")
    assert u.confidence == pytest.approx(np.exp(-0.2))


# --- plain dialogue transcripts: the 29 real mpgt conversations ------------------------------
MPGT = Path(__file__).resolve().parents[2] / "tests" / "data" / "real" / "mpgt"
MPGT_PEOPLE = "id,role,name,aliases\nA,human,,LP;LC\nB,human,,RP;RC\nrobot,robot,ARI,\n"


def test_every_mpgt_conversation_imports(tmp_path: Path) -> None:
    people = write(tmp_path / "mpgt.csv", MPGT_PEOPLE)
    files = sorted(MPGT.glob("convo*.txt"))
    assert len(files) == 29
    who = {"LP": "A", "LC": "A", "RP": "B", "RC": "B", "ARI": "robot"}
    turns_total = answered_total = 0
    summaries = []
    for k, f in enumerate(files):
        # Independent parse: everything before the first " # " is "SPEAKER: text".
        turns = [
            line.split(" # ")[0].split(": ", 1)
            for line in f.read_text().splitlines()
            if line.strip()
        ]
        out = tmp_path / f"{f.stem}.mcap"
        args = [
            "record",
            "import",
            "-p",
            str(people),
            "--blank-video",
            "16x16@1",
            "-t",
            str(f),
            "--respond-from-next-turn",
            "--start",
            "0",
            "-o",
            str(out),
        ]
        if k == 0:  # the options of the assumed timing, on one of them
            args[-2:-2] = ["--turn-seconds", "2", "--gap-seconds", "1"]
        assert main(args) == 0, f
        log = SessionLog(out)
        utts, anns = log.labels()
        assert [(u.speaker, u.text) for u in utts] == [(who[s], t.strip()) for s, t in turns], f
        turn, gap = (2.0, 1.0) if k == 0 else (2.5, 0.5)
        assert [rel(log, u.start_ns) for u in utts] == pytest.approx(
            [i * (turn + gap) for i in range(len(turns))]
        )
        assert [u.duration_s for u in utts] == pytest.approx([turn] * len(turns))
        assert len(anns) == len(utts)
        summaries.append(SessionSummary(0.0, "task", utts, anns, frozenset({"robot", "ari"})))
        for i, u in enumerate(utts):
            a = anns[u.id]
            answered = turns[i][0] != "ARI" and i + 1 < len(turns) and turns[i + 1][0] == "ARI"
            assert (a.respond, a.respond_to) == ((True, (u.speaker,)) if answered else (False, ()))
            assert a.gaze_target == "none" and a.gaze_category is None
            assert a.extra["unannotated"] == ["listeners", "gaze"]
            answered_total += answered
        turns_total += len(turns)
    human = 768 - 279  # the files' own counts: 768 turns, 279 of them ARI's
    assert turns_total == 768 and human == 489
    assert 0 < answered_total < human
    # The real conversation's statistics `record synth` prints beside the simulator's.
    real = conversation_stats(summaries)
    for f in dataclasses.fields(real):
        tolerance = 0.05 if "pct" in f.name else 0.005
        assert getattr(real, f.name) == pytest.approx(
            getattr(MPGT_CONVERSATION, f.name), abs=tolerance
        ), f.name
    assert real.answered_pct == pytest.approx(100 * answered_total / human)


def test_next_turn_labels_come_from_the_source_before_anything_is_dropped(
    tmp_path: Path, capsys
) -> None:
    """The 4.4-s real clip holds only the first turn of the real convo1 ("LP: Hello
    ARI."); the robot's reply, outside the video, is left out with --force, and still
    says that the robot answered A: the export gives respond A, not "no"."""
    people = write(tmp_path / "mpgt.csv", MPGT_PEOPLE)
    gif, convo = REAL / "faces" / "two_people_head_pose.gif", MPGT / "convo1.txt"
    out = tmp_path / "c1.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(people),
                "--scene",
                str(gif),
                "--eye",
                str(gif),
                "-t",
                str(convo),
                "--respond-from-next-turn",
                "--force",
                "--no-faces",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    turns = [
        line.split(" # ")[0].split(": ", 1)
        for line in convo.read_text().splitlines()
        if line.strip()
    ]
    assert turns[0][0] == "LP" and turns[1][0] == "ARI"  # the source: ARI answers LP (A)
    log = SessionLog(out)
    utts, anns = log.labels()
    assert [u.text for u in utts] == [turns[0][1].strip()]
    a = anns[utts[0].id]
    assert (a.respond, a.respond_to) == (True, ("A",))
    assert main(["record", "export", str(out), "--to", "csv", "-o", str(tmp_path / "c1.csv")]) == 0
    rows = (tmp_path / "c1.csv").read_text().splitlines()
    assert rows[1].endswith(",A") and rows[1].startswith("1,0.000,2.500,Hello ARI.,A,")
    # A dialogue that does not fit the video names the options that set its times.
    assert "--turn-seconds" in err and "--gap-seconds" in err
