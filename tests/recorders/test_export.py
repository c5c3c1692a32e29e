"""`mhri-replay record export`: annotations back out as Table III CSV and ELAN, and an
import of the export gives the same labels (times relative to the session start)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from test_import import REAL, TABLE, VTT, make_video, write

from mhri_replay.cli import main
from mhri_replay.logs.reader import SessionLog

NS = 1_000_000_000


def labels(path: Path) -> tuple[list, dict]:
    log = SessionLog(path)
    t0 = log.info.extra["t0_ns"]
    utts, anns = log.labels()
    return (
        [(u.id, u.start_ns - t0, u.end_ns - t0, u.speaker, u.text) for u in utts],
        {
            k: (
                a.speaker,
                a.listeners,
                a.gaze_target,
                a.gaze_category,
                a.respond,
                a.respond_to,
                a.extra,
            )
            for k, a in anns.items()
        },
    )


@pytest.fixture(scope="module")
def real_eaf(tmp_path_factory) -> tuple[Path, list[str]]:
    """The real ELAN file imported (a log, and the import's arguments before -a)."""
    d = tmp_path_factory.mktemp("eaf")
    kids = write(
        d / "kids.csv",
        "id,role,name\n"
        + "".join(f"{s},human,{s}\n" for s in ("CHI", "FA1", "FA2", "UC1", "UC2", "UC3")),
    )
    first = d / "first.mcap"
    base = ["record", "import", "-p", str(kids), "--blank-video", "16x16@1"]
    assert main([*base, "-a", str(REAL / "childproject_example.eaf"), "-o", str(first)]) == 0
    return first, base


def test_elan_round_trip(tmp_path: Path, real_eaf) -> None:
    first, base = real_eaf
    again = tmp_path / "again.mcap"
    eaf = tmp_path / "out.eaf"
    assert main(["record", "export", str(first), "--to", "eaf", "-o", str(eaf)]) == 0
    assert main([*base, "-a", str(eaf), "-o", str(again)]) == 0
    assert labels(again) == labels(first)
    # The codes go back out as codes, on the tiers they came from.
    text = eaf.read_text()
    assert 'TIER_ID="xds@FA1"' in text and "<ANNOTATION_VALUE>C</ANNOTATION_VALUE>" in text


def test_csv_round_trip(tmp_path: Path) -> None:
    people = write(
        tmp_path / "people.csv",
        "id,role,name,aliases\nA,human,Diane,\nB,human,Sheila,\nrobot,robot,Pepper,\n",
    )
    scene = make_video(tmp_path / "scene.mp4", 3.0)
    common = [
        "record",
        "import",
        "-p",
        str(people),
        "--scene",
        str(scene),
        "--eye",
        str(scene),
        "--start",
        "1714557600",
    ]
    first, again = tmp_path / "first.mcap", tmp_path / "again.mcap"
    assert (
        main(
            [
                *common,
                "-t",
                str(write(tmp_path / "t.vtt", VTT)),
                "-a",
                str(write(tmp_path / "t.csv", TABLE)),
                "-o",
                str(first),
            ]
        )
        == 0
    )
    out = tmp_path / "out.csv"
    assert main(["record", "export", str(first), "--to", "csv", "-o", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert [r["content"] for r in rows] == [
        "Hello robot",
        "Hi! What can I do for you?",
        "Where is the lab?",
    ]
    assert [(r["start"], r["listeners"], r["gaze"], r["respond"]) for r in rows] == [
        ("0.200", "robot", "robot", "no"),
        ("1.000", "A;B", "A", "no"),
        ("1.700", "robot", "A", "B"),
    ]
    # The export is a transcript and annotations at once.
    assert main([*common, "-a", str(out), "-o", str(again)]) == 0
    assert labels(again) == labels(first)
    # And it also links to the original transcript by index.
    assert (
        main(
            [
                *common,
                "-t",
                str(tmp_path / "t.vtt"),
                "-a",
                str(out),
                "-o",
                str(tmp_path / "third.mcap"),
            ]
        )
        == 0
    )
    assert labels(tmp_path / "third.mcap") == labels(first)


def test_csv_export_ends_its_lines_with_lf(tmp_path: Path, real_eaf) -> None:
    """The CSV ends every line with LF, not the csv module's CRLF: a line-based tool
    (`sed 's/,no$/,none/'`, `grep ',B$'`) sees the last field as written. A real ELAN file
    imported, then exported, and the bundled sample log."""
    real, _ = real_eaf
    sample = Path(__file__).resolve().parents[2] / "mhri_replay/sample_logs/task_01.mcap"
    for log in (real, sample):
        out = tmp_path / f"{log.stem}.csv"
        assert main(["record", "export", str(log), "--to", "csv", "-o", str(out)]) == 0
        data = out.read_bytes()
        assert b"\r" not in data, f"{log.name}: CR in the export"
        lines = data.decode().split("\n")
        assert lines[-1] == "" and len(lines) > 2
        header = lines[0].split(",")
        assert header[-1] == "respond"
        # Every row's last field is the respond column, as a line tool reads it.
        rows = list(csv.DictReader(out.open(newline="")))
        assert len(rows) == len(lines) - 2
        assert all(
            line.rsplit(",", 1)[-1] == r["respond"]
            for line, r in zip(lines[1:-1], rows, strict=True)
            if "\n" not in r["content"]
        )
