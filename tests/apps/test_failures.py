"""``failures``: every wrong response decision of a corpus, ranked, against a direct
computation; the worst N recorded, each with its context, read back with Rerun's reader."""

from __future__ import annotations

import pyarrow.parquet as pq
import pytest
from conftest import write_log
from readback import read_rrd
from rerun.chunk import RrdReader

from mhri_replay.cli import main
from mhri_replay.core.constants import ENTITY_FAILURES
from mhri_replay.core.vocabulary import failure_kind
from mhri_replay.engine.evaluate import session_rows
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.checkpoint import load_checkpoint

TOP = 3


@pytest.fixture(scope="module")
def mined(tmp_path_factory):
    root = tmp_path_factory.mktemp("failures")
    (root / "logs").mkdir()
    for k in range(3):
        write_log(root / "logs" / f"s{k}.mcap", seconds=8, seed=20 + k, utterance_s=1.0)
    (root / "logs" / "junk.mcap").write_bytes(b"not a log")
    out, rrd = root / "failures.parquet", root / "worst.rrd"
    rc = main(["failures", str(root / "logs"), "--out", str(out), "--save", str(rrd),
               "--top", str(TOP), "--workers", "0", "--no-progress"])
    assert rc == 0
    return root, pq.read_table(out).to_pandas(), rrd


def test_every_failure_is_listed_the_confident_first(mined):
    root, ranked, _ = mined
    lm = load_checkpoint(None)
    wrong = set()
    for k in range(3):
        df = session_rows(lm, SessionLog(root / "logs" / f"s{k}.mcap"))
        df = df[(df.method == lm.name) & df.scored & (df.correct == False)]  # noqa: E712
        wrong |= set(zip(df.session, df.utterance_id, strict=True))
    assert wrong and set(zip(ranked.session, ranked.utterance_id, strict=True)) == wrong
    assert len(ranked) == len(wrong) and list(ranked["rank"]) == list(range(1, len(wrong) + 1))
    assert ranked.response_p.is_monotonic_decreasing
    assert (ranked.response_p >= ranked.response_true_p).all()  # it chose its wrong decision
    assert list(ranked.kind) == [failure_kind(t, p) for t, p in
                                 zip(ranked.response_true, ranked.response_pred, strict=True)]
    assert ranked.gaze_category.notna().all() and "junk" not in " ".join(ranked.log)


def test_the_worst_are_recorded_with_their_context(mined):
    _, ranked, rrd = mined
    worst = ranked.head(TOP)
    sessions = list(dict.fromkeys(worst.session))
    recordings = [r.recording_id.split(":")[0] for r in RrdReader(rrd).recordings()]
    assert sorted(recordings) == sorted(sessions)  # the reader's order need not be the writer's
    for session in sessions:
        rows = read_rrd(rrd, recordings.index(session))
        logged = sorted(p.rsplit("/", 1)[1] for p in rows if p.startswith(f"/{ENTITY_FAILURES}/"))
        assert logged == sorted(worst[worst.session == session].utterance_id)
        shown = set(rows["/transcript"]["utterance"].dropna().astype(int))
        idx = set(worst[worst.session == session]["index"])
        assert shown == {i for f in idx for i in (f - 1, f) if i >= 0}


def test_bad_options_are_one_line(mined, capsys):
    root, _, _ = mined
    for args in (["--top", "0"], ["--out", str(root / "x.csv")], ["--save", str(root / "x.txt")],
                 ["--workers", "-2"]):
        assert main(["failures", str(root / "logs"), *args]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and "\n" not in err
