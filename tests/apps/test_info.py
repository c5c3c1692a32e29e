"""`mhri-replay info`: participants, duration, topics, labels, and warnings."""

from __future__ import annotations

import json
from collections import Counter

from mhri_replay.apps.info import inspect_log
from mhri_replay.cli import main
from mhri_replay.logs.writer import SessionWriter


def test_info_report(tmp_path, make_log, capsys):
    made = make_log(tmp_path, seconds=6, fps=10, audio=True)
    r = inspect_log(made.path)
    assert [p["id"] for p in r.participants] == ["A", "B", "robot"]
    assert r.participants[0]["role"] == "human" and r.participants[2]["role"] == "robot"
    assert abs(r.duration_s - 5.9) < 0.05
    topics = {t["topic"]: t for t in r.topics}
    assert topics["/camera/scene/compressed"]["count"] == 60
    assert topics["/camera/scene/compressed"]["rate_hz"] == 10.0
    assert topics["/transcript"]["count"] == len(made.utterances) == r.utterances == r.annotated
    assert r.labels["speaker"] == dict(Counter(u.speaker for u in made.utterances))
    assert len(r.labels["speaker"]) == 3
    n_yes = sum(a.respond for a in made.annotations.values())
    assert sum(v for k, v in r.labels["respond"].items() if k.startswith("yes")) == n_yes
    assert r.warnings == []

    assert main(["info", str(made.path)]) == 0
    out = capsys.readouterr().out
    assert "participants:" in out and "Person A" in out and "warnings: none" in out
    assert "/camera/robot_eye/compressed" in out and "10.00 Hz" in out
    assert main(["info", "--json", str(made.path)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data[0]["utterances"] == len(made.utterances) and data[0]["truncated"] is False


def test_info_warns_of_gaps_and_utterances_without_frames(tmp_path, make_log):
    made = make_log(tmp_path, seconds=5, fps=10, annotate=False)
    t0 = made.frames[0][1]
    lo, hi = t0 + 1_000_000_000, t0 + 2_500_000_000
    path = tmp_path / "gap.mcap"
    events = [(t, 0, (c, t, j)) for c, t, j in made.frames if not lo < t < hi]
    events += [(u.end_ns, 1, u) for u in made.utterances]
    with SessionWriter(path, made.info) as w:
        for _, kind, x in sorted(events, key=lambda e: (e[0], e[1])):
            w.write_image(*x) if kind == 0 else w.write_utterance(x)
    r = inspect_log(path)
    gaps = [w for w in r.warnings if w.startswith("gap in")]
    assert len(gaps) == 2 and all("1.50 s from 1.00 s" in g for g in gaps), r.warnings
    silent = [u.id for u in made.utterances if lo < u.start_ns and u.end_ns < hi]
    assert silent and all(
        any(f"'{uid}'" in w and "no video frames" in w for w in r.warnings) for uid in silent
    )
    assert any("no annotations" in w for w in r.warnings)


def test_info_over_a_folder(tmp_path, make_log, capsys):
    make_log(tmp_path, "a.mcap", seconds=2)
    make_log(tmp_path, "b.mcap", seconds=3, seed=1)
    assert main(["info", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "a.mcap" in out and "b.mcap" in out and "session test-1" in out
