"""`mhri-replay record annotate`: new labels for an existing log, every other message kept
byte for byte, the original never lost. Logs are real MCAP files in tmp_path, compared
record by record with the mcap library's own reader."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from mhri_replay.cli import main
from mhri_replay.logs.reader import SessionLog

LABEL_TOPICS = ("/transcript", "/annotations")


def everything(path: Path) -> dict:
    """Header, channels with their schemas, metadata, attachments and messages, all off
    the label topics, as the mcap library reads them (ids replaced by what they name)."""
    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        schemas = {sid: (s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channels = {
            c.topic: (c.message_encoding, schemas.get(c.schema_id), dict(c.metadata))
            for c in summary.channels.values()
            if c.topic not in LABEL_TOPICS
        }
        msgs = [
            (ch.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _, ch, m in r.iter_messages(log_time_order=True)
            if ch.topic not in LABEL_TOPICS
        ]
        return {
            "profile": r.get_header().profile,
            "channels": channels,
            "messages": msgs,
            "metadata": {
                m.name: dict(m.metadata) for m in r.iter_metadata() if m.name != "mhri.session"
            },
            "attachments": [
                (a.name, a.media_type, a.log_time, a.data) for a in r.iter_attachments()
            ],
        }


def with_foreign_records(src: Path, dst: Path) -> None:
    """``src`` as another tool might have written it: publish times and sequence numbers
    of its own, a topic this project does not know with channel metadata, an
    attachment and a metadata record."""
    with open(src, "rb") as f, open(dst, "wb") as out:
        r = make_reader(f)
        w = Writer(out, compression=CompressionType.ZSTD)
        w.start(profile="mhri", library="another recorder 0.1")
        for m in r.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        w.add_metadata("robot.calibration", {"arm": "left", "version": "3"})
        w.add_attachment(5, 6, "notes.txt", "text/plain", b"recorded in room 2")
        summary = r.get_summary()
        sids = {
            sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()
        }
        cids = {
            cid: w.register_channel(
                c.topic, c.message_encoding, sids[c.schema_id], {"frame_id": c.topic.strip("/")}
            )
            for cid, c in summary.channels.items()
        }
        joints = w.register_channel(
            "/robot/joints",
            "json",
            w.register_schema("robot.Joints", "jsonschema", b"{}"),
            {"rate": "5"},
        )
        for i, (_, ch, m) in enumerate(r.iter_messages(log_time_order=True)):
            w.add_message(cids[ch.id], m.log_time, m.data, m.log_time - 1000 - i, 7 * i)
            if i % 10 == 0:
                w.add_message(joints, m.log_time, b'{"head": %d}' % i, m.log_time + 3, i)
        w.finish()


def test_annotate_replaces_labels_and_keeps_everything_else(tmp_path: Path, make_log) -> None:
    made = make_log(tmp_path, "plain.mcap", seconds=4.0, audio=True)
    log_path = tmp_path / "session.mcap"
    with_foreign_records(made.path, log_path)
    before = everything(log_path)
    original = log_path.read_bytes()
    # Export, correct as a person would (a speaker, a text, a response), annotate.
    assert (
        main(["record", "export", str(log_path), "--to", "csv", "-o", str(tmp_path / "s.csv")]) == 0
    )
    rows = (tmp_path / "s.csv").read_text(encoding="utf-8").splitlines()
    fields = rows[1].split(",")
    fields[3], fields[8] = "hello robot, corrected", "A"
    fields[3] = '"' + fields[3] + '"'
    rows[1] = ",".join(fields)
    (tmp_path / "fixed.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    out = tmp_path / "annotated.mcap"
    assert (
        main(
            ["record", "annotate", str(log_path), "-a", str(tmp_path / "fixed.csv"), "-o", str(out)]
        )
        == 0
    )
    assert log_path.read_bytes() == original  # the input is never touched
    assert everything(out) == before
    old, new = SessionLog(log_path), SessionLog(out)
    assert new.utterances[0].text == "hello robot, corrected"
    assert new.annotations[new.utterances[0].id].respond_to == ("A",)
    assert [u.text for u in new.utterances[1:]] == [u.text for u in old.utterances[1:]]
    assert new.info.participants == old.info.participants
    assert new.info.cameras == old.info.cameras
    keep = {k: v for k, v in new.info.extra.items() if k not in ("annotated", "t0_ns")}
    assert keep == old.info.extra
    assert new.info.extra["annotated"]["annotations"] == str(tmp_path / "fixed.csv")
    # Annotations by index (Table III) label the log's own transcript, source kept.
    table = tmp_path / "t3.csv"
    table.write_text(
        "index,content,speaker,listeners,gaze,respond\n"
        f"2,{old.utterances[1].text},{old.utterances[1].speaker},robot,robot,no\n",
        encoding="utf-8",
    )
    assert main(["record", "annotate", str(out), "-a", str(table), "--in-place"]) == 0
    again = SessionLog(out)
    assert [(u.text, u.source, u.confidence) for u in again.utterances] == [
        (u.text, u.source, u.confidence) for u in new.utterances
    ]
    assert list(again.annotations.values())[0].listeners == ("robot",)
    assert len(again.annotations) == 1
    assert everything(out) == before


def test_problems_are_listed_and_nothing_is_written(tmp_path: Path, make_log, capsys) -> None:
    made = make_log(tmp_path, seconds=3.0)
    original = made.path.read_bytes()
    vtt = tmp_path / "t.vtt"
    vtt.write_text(
        "WEBVTT\n\n00:00:00.100 --> 00:00:00.900\n<v A>fine</v>\n\n"
        "00:00:01.000 --> 00:00:01.500\n<v Zed>who is this</v>\n\n"
        "00:00:09.000 --> 00:00:09.500\n<v B>after the video</v>\n",
        encoding="utf-8",
    )
    assert main(["record", "annotate", str(made.path), "-t", str(vtt), "--in-place"]) == 2
    err = capsys.readouterr().err
    assert (
        "2 problems" in err
        and "unknown participant 'Zed'" in err
        and "lies outside the video" in err
        and f"{vtt}:6" in err
        and "Traceback" not in err
    )
    assert made.path.read_bytes() == original
    assert (
        main(["record", "annotate", str(made.path), "-t", str(vtt), "--force", "--in-place"]) == 0
    )
    log = SessionLog(made.path)
    assert [u.text for u in log.utterances] == ["fine"]
    assert len(log.info.extra["annotated"]["problems_ignored"]) == 2
    assert main(["record", "annotate", str(made.path), "-t", str(vtt)]) == 2  # no -o
    assert "--in-place" in capsys.readouterr().err
    text = vtt.read_text()
    assert main(["record", "annotate", str(made.path), "-t", str(vtt), "-o", str(vtt)]) == 2
    assert "also an input" in capsys.readouterr().err and vtt.read_text() == text


def test_a_full_disk_leaves_the_log_as_it_was(tmp_path: Path, make_log) -> None:
    made = make_log(tmp_path, seconds=3.0, audio=True)
    original = made.path.read_bytes()
    # A file-size limit below the log's size: the rewrite fails part way (EFBIG).
    code = (
        "import resource, sys\n"
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({len(original) // 2},) * 2)\n"
        "from mhri_replay.cli import main\n"
        f"sys.exit(main(['record', 'annotate', {str(made.path)!r}, "
        "'--respond-from-next-turn', '--in-place']))\n"
    )
    r = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**os.environ},
        timeout=120,
    )
    assert r.returncode == 2, r.stderr
    assert "no space left" in r.stderr and "Traceback" not in r.stderr
    assert made.path.read_bytes() == original
    assert sorted(p.name for p in tmp_path.iterdir()) == [made.path.name]


def test_a_kill_mid_write_leaves_the_old_log_or_the_new_one(tmp_path: Path, make_log) -> None:
    """SIGKILL while --in-place writes: the path holds the whole old log or the whole new
    one, never a part (the new file is renamed over the old one only when complete)."""
    import signal
    import time

    made = make_log(tmp_path, seconds=30.0, fps=10.0, audio=True)
    original = made.path.read_bytes()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "mhri_replay",
            "record",
            "annotate",
            str(made.path),
            "--respond-from-next-turn",
            "--in-place",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline:
        if any(".tmp" in p.name and p.stat().st_size > 0 for p in tmp_path.iterdir()):
            proc.send_signal(signal.SIGKILL)  # half-way through writing the new log
            break
        time.sleep(0.001)
    proc.wait(timeout=60)
    now = made.path.read_bytes()
    if now != original:  # it finished first: then the new log is whole
        assert proc.returncode == 0 and SessionLog(made.path).annotations
    else:
        assert proc.returncode == -signal.SIGKILL, "killed while writing, the log untouched"


def test_annotate_without_a_participant_list_keeps_its_aliases(tmp_path: Path) -> None:
    """The aliases of the list given to import (speaker90 is Diane, A) stay with the log:
    annotate without -p resolves the real RTTM's labels by them; a label nobody has is
    still refused."""
    real = Path(__file__).resolve().parents[1] / "data" / "real"
    people = tmp_path / "people.csv"
    people.write_text(
        "id,role,name,aliases\nA,human,Diane,speaker90\nB,human,Sheila,speaker91\n"
        "robot,robot,Pepper,\n"
    )
    log = tmp_path / "imported.mcap"
    assert (
        main(
            [
                "record",
                "import",
                "-p",
                str(people),
                "--blank-video",
                "16x16@2",
                "--audio",
                str(real / "pyannote_sample.wav"),
                "-t",
                str(real / "pyannote_sample.stm"),
                "-o",
                str(log),
            ]
        )
        == 0
    )
    assert SessionLog(log).info.extra["aliases"] == {"A": ["speaker90"], "B": ["speaker91"]}
    out = tmp_path / "annotated.mcap"
    assert (
        main(
            [
                "record",
                "annotate",
                str(log),
                "-t",
                str(real / "pyannote_sample.rttm"),
                "-o",
                str(out),
            ]
        )
        == 0
    )
    done = SessionLog(out)
    want = {"speaker90": "A", "speaker91": "B"}
    turns = sorted(
        (float(f[3]), want[f[7]])
        for f in (line.split() for line in (real / "pyannote_sample.rttm").read_text().splitlines())
    )
    assert [u.speaker for u in done.utterances] == [w for _, w in turns]
    assert done.info.extra["aliases"] == {"A": ["speaker90"], "B": ["speaker91"]}
    stranger = tmp_path / "stranger.rttm"
    stranger.write_text("SPEAKER x 1 1.00 0.50 <NA> <NA> speaker77 <NA> <NA>\n")
    assert (
        main(["record", "annotate", str(log), "-t", str(stranger), "-o", str(tmp_path / "x.mcap")])
        == 2
    )
    assert not (tmp_path / "x.mcap").exists()
