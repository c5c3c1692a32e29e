"""Bounds on imports: every number a transcript, a participant list, a tier mapping, a WAV
header or an option gives is checked before it sizes anything, and every file a user can
hand over ends in one line (or a list of problems with their lines), never a traceback,
a runaway write or an overwritten input. Runs the real `record import` command."""

from __future__ import annotations

import json
import struct
import wave
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mhri_replay.cli import main
from mhri_replay.core.limits import MAX_SESSION_S
from mhri_replay.logs.reader import SessionLog

PEOPLE = "id,role,name,aliases\nA,human,Diane,speaker90\nB,human,Sheila,\nrobot,robot,Pepper,\n"


def run_import(
    tmp: Path, capsys, *args: str, people: str = PEOPLE, people_name="people.csv"
) -> tuple[int, str]:
    (tmp / people_name).write_text(people, encoding="utf-8")
    rc = main(["record", "import", "-p", str(tmp / people_name), "--blank-video", "16x16@1", *args])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


def assert_nothing_left(tmp: Path) -> None:
    """No output, no temporary file of one."""
    assert not list(tmp.glob("*.mcap")) and not list(tmp.glob(".*tmp*")), list(tmp.iterdir())


HOSTILE_TRANSCRIPTS = {
    "vtt_cue_past_a_day": (
        "t.vtt",
        "WEBVTT\n\n99999999:00:00.000 --> 99999999:00:05.000\nDiane: hello\n",
    ),
    "whisper_time_1e400": ("t.json", '{"segments": [{"start": 1e400, "end": 2, "text": "x"}]}'),
    "whisper_nested": ("t.json", '{"segments": ' + "[" * 100_000 + "]" * 100_000 + "}"),
    "whisper_segment_not_object": ("t.json", '{"segments": [5, "x"]}'),
    "google_time_1e400": (
        "g.json",
        '{"results": [{"alternatives": [{"transcript": "hi", '
        '"words": [{"startTime": 1e400, "endTime": "1s", "word": "hi"}]}]}]}',
    ),
    "google_not_objects": ("g.json", '{"results": [1, "two", null]}'),
    "google_alternatives_not_list": ("g.json", '{"results": [{"alternatives": 5}]}'),
    "google_confidence_nan": (
        "g.json",
        '{"results": [{"alternatives": [{"transcript": "hi", '
        '"confidence": NaN, "words": []}], "resultEndTime": "1s"}]}',
    ),
    "rttm_1e308": ("t.rttm", "SPEAKER f 1 1e308 1e308 <NA> <NA> A <NA> <NA>\n"),
    "csv_field_over_128k": ("t.csv", 'start,end,speaker,text\n0,1,A,"' + "x" * 200_000 + '"\n'),
    "csv_text_over_limit": ("t.csv", "start,end,speaker,text\n0,1,A," + "y" * 20_000 + "\n"),
    "srt_past_a_day": ("t.srt", "1\n30:00:00,000 --> 30:00:01,000\nDiane: hi\n"),
}


@pytest.mark.parametrize("name", sorted(HOSTILE_TRANSCRIPTS))
def test_a_hostile_transcript_is_a_problem_line_not_a_traceback(tmp_path, capsys, name):
    file, text = HOSTILE_TRANSCRIPTS[name]
    (tmp_path / file).write_text(text, encoding="utf-8")
    rc, err = run_import(
        tmp_path,
        capsys,
        "-t",
        str(tmp_path / file),
        "--start",
        "0",
        "-o",
        str(tmp_path / "out.mcap"),
    )
    assert rc == 2 and err.startswith("error: "), err
    assert_nothing_left(tmp_path)


def test_whisper_logprob_above_zero_is_confidence_one(tmp_path, capsys):
    seg = [
        {"start": 0, "end": 1, "text": "hi", "speaker": "A", "avg_logprob": 1000},
        {"start": 1, "end": 2, "text": "ho", "speaker": "B", "avg_logprob": -0.5},
    ]
    (tmp_path / "t.json").write_text(json.dumps({"segments": seg}))
    rc, err = run_import(
        tmp_path,
        capsys,
        "-t",
        str(tmp_path / "t.json"),
        "--start",
        "0",
        "-o",
        str(tmp_path / "out.mcap"),
    )
    assert rc == 0, err
    assert [u.confidence for u in SessionLog(tmp_path / "out.mcap").utterances] == [
        1.0,
        pytest.approx(0.6065, abs=1e-3),
    ]


@pytest.mark.parametrize(
    "people,name",
    [
        (
            '[{"id": "A", "role": "human", "aliases": 5}, {"id": "robot", "role": "robot"}]',
            "p.json",
        ),
        ('[{"id": "A", "role": "human", "name": 7}]', "p.json"),
        ('[{"id": "A", "role": "human", "position": [1e400, 0, 0]}]', "p.json"),
        ("[" * 50_000 + "]" * 50_000, "p.json"),
        ('id,role,name\nA,human,"' + "n" * 200_000 + '"\n', "p.csv"),
        ("id,role,name,x,y,z\nA,human,A,inf,0,0\n", "p.csv"),
    ],
)
def test_a_hostile_participant_list_is_one_problem(tmp_path, capsys, people, name):
    (tmp_path / "t.csv").write_text("start,end,speaker,text\n0,1,A,hi\n")
    rc, err = run_import(
        tmp_path,
        capsys,
        "-t",
        str(tmp_path / "t.csv"),
        "--start",
        "0",
        "-o",
        str(tmp_path / "out.mcap"),
        people=people,
        people_name=name,
    )
    assert rc == 2 and err.startswith("error: ")
    assert_nothing_left(tmp_path)


@pytest.mark.parametrize(
    "mapping",
    [
        '{"speaker_tiers": 5}',
        '{"addressee_codes": "C"}',
        '{"addressee_codes": {"C": [1]}}',
        "[1, 2]",
        '{"gaze_tier": null}',
    ],
)
def test_a_tier_mapping_of_wrong_types_is_one_line(tmp_path, capsys, mapping):
    (tmp_path / "map.json").write_text(mapping)
    (tmp_path / "a.eaf").write_text("<x/>")
    rc, err = run_import(
        tmp_path,
        capsys,
        "-a",
        str(tmp_path / "a.eaf"),
        "--tier-mapping",
        str(tmp_path / "map.json"),
        "-o",
        str(tmp_path / "out.mcap"),
    )
    assert rc == 2 and err.count("\n") == 1 and "tier mapping" in err


@pytest.mark.parametrize(
    "option",
    [
        ["--offset", "transcript=inf"],
        ["--offset", "transcript=nan"],
        ["--offset", f"audio={2 * MAX_SESSION_S}"],
        ["--start", "-5"],
        ["--start", "1e300"],
        ["--start", "nan"],
        ["--start", "9999-01-01T00:00:00"],
        ["--fps", "nan"],
        ["--blank-video", "16x16@nan"],
        ["--blank-video", "99999x16@1"],
    ],
)
def test_an_option_out_of_range_is_one_line(tmp_path, capsys, option):
    (tmp_path / "t.csv").write_text("start,end,speaker,text\n0,1,A,hi\n")
    rc, err = run_import(
        tmp_path, capsys, "-t", str(tmp_path / "t.csv"), *option, "-o", str(tmp_path / "out.mcap")
    )
    assert rc == 2 and err.count("\n") == 1 and err.startswith("error: "), err
    assert option[0] in err, err  # the option at fault is named, not another one
    assert_nothing_left(tmp_path)


def test_a_wav_header_claiming_4gb_is_refused_before_writing(tmp_path, capsys):
    wav = tmp_path / "mic.wav"
    with wave.open(str(wav), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(16000)
        w.writeframes(b"\0" * 1000)
    raw = bytearray(wav.read_bytes())
    data_at = raw.index(b"data") + 4
    raw[data_at : data_at + 4] = struct.pack("<I", 0xFFFFFF00)  # 4 GB of samples claimed
    raw[4:8] = struct.pack("<I", 0xFFFFFF00 + 36)
    wav.write_bytes(bytes(raw))
    (tmp_path / "t.csv").write_text("start,end,speaker,text\n0,0.02,A,hi\n")
    rc, err = run_import(
        tmp_path,
        capsys,
        "--audio",
        str(wav),
        "-t",
        str(tmp_path / "t.csv"),
        "-o",
        str(tmp_path / "out.mcap"),
    )
    assert rc == 2 and "header claims" in err
    assert_nothing_left(tmp_path)


def test_import_onto_its_own_transcript_is_refused(tmp_path, capsys):
    t = tmp_path / "t.csv"
    t.write_text("start,end,speaker,text\n0,1,A,hi\n")
    before = t.read_bytes()
    rc, err = run_import(tmp_path, capsys, "-t", str(t), "-o", str(t))
    assert rc == 2 and "also an input" in err
    assert t.read_bytes() == before


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    cues=st.lists(
        st.tuples(
            st.one_of(
                st.floats(allow_nan=True, allow_infinity=True),
                st.integers(min_value=-(10**30), max_value=10**30),
            ),
            st.floats(min_value=0, max_value=1e6),
            st.sampled_from(["A", "B", "robot", "Z", ""]),
            st.text(max_size=40),
        ),
        min_size=1,
        max_size=6,
    )
)
@pytest.mark.slow
def test_any_csv_transcript_imports_or_is_one_report(tmp_path_factory, cues):
    """Valid-but-extreme and plainly wrong CSV transcripts: the import writes a log the
    reader accepts, or stops with its problems listed; never a traceback, never a log
    longer than a session may last."""
    import contextlib
    import io

    tmp = tmp_path_factory.mktemp("cues")
    import csv as csvmod

    buf = io.StringIO()
    w = csvmod.writer(buf)
    w.writerow(["start", "end", "speaker", "text"])
    for start, dur, who, text in cues:
        w.writerow(
            [start, (start + dur) if isinstance(start, int) else f"{start + dur}", who, text]
        )
    (tmp / "t.csv").write_text(buf.getvalue(), encoding="utf-8")
    (tmp / "people.csv").write_text(PEOPLE)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(
            [
                "record",
                "import",
                "-p",
                str(tmp / "people.csv"),
                "--blank-video",
                "16x16@1",
                "-t",
                str(tmp / "t.csv"),
                "--start",
                "0",
                "-o",
                str(tmp / "out.mcap"),
            ]
        )
    assert rc in (0, 2) and "Traceback" not in err.getvalue()
    if rc == 0:
        log = SessionLog(tmp / "out.mcap")
        assert log.duration_s <= MAX_SESSION_S + 1
        log.labels()
    else:
        assert not (tmp / "out.mcap").exists()


def test_a_table_iii_with_an_empty_gaze_column_evaluates_to_one_line(tmp_path, capsys):
    """A missing field never produces a traceback: the import keeps the rows and eval
    scores them in the column of rows without a gaze category."""
    (tmp_path / "t.csv").write_text(
        "start,end,speaker,text\n0,1,A,hello robot\n1.5,2.5,robot,hi\n3,4,B,where is it\n"
    )
    (tmp_path / "a.csv").write_text(
        "index,content,speaker,listeners,gaze,respond\n"
        "1,hello robot,A,robot,,A\n2,hi,robot,A;B,,no\n"
        "3,where is it,B,robot,,B\n"
    )
    out = tmp_path / "s.mcap"
    rc, err = run_import(
        tmp_path,
        capsys,
        "-t",
        str(tmp_path / "t.csv"),
        "-a",
        str(tmp_path / "a.csv"),
        "--start",
        "0",
        "-o",
        str(out),
    )
    assert rc == 0, err
    rc = main(["eval", str(out)])
    captured = capsys.readouterr()
    assert rc == 0 and "Traceback" not in captured.err, captured.err
    assert "n = 2 scored utterances" in captured.out
