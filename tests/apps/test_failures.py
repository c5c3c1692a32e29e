"""``failures``: every wrong response decision of a corpus, ranked, against a direct
computation; the worst N recorded, each with its context, read back with Rerun's reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import write_log
from readback import read_blueprint, read_rrd
from rerun.chunk import RrdReader

from mhri_replay.cli import main
from mhri_replay.core.constants import TIMELINE_FAILURE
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
    rc = main(
        [
            "failures",
            str(root / "logs"),
            "--out",
            str(out),
            "--save",
            str(rrd),
            "--top",
            str(TOP),
            "--workers",
            "0",
            "--no-progress",
        ]
    )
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
    assert list(ranked.kind) == [
        failure_kind(t, p) for t, p in zip(ranked.response_true, ranked.response_pred, strict=True)
    ]
    assert ranked.gaze_category.notna().all() and "junk" not in " ".join(ranked.log)


def test_the_worst_are_one_step_each_in_rank_order(mined):
    """--save: one recording whose ``failure`` timeline has one step a failure, in the
    order listed, across sessions; at each step the card, the cameras (the last frame at
    or before its decision), the transcript around it, the ranked list and the window
    plot are that failure's; the viewer opens on that timeline."""
    root, ranked, rrd = mined
    worst = ranked.head(TOP)
    assert len(RrdReader(rrd).recordings()) == 1
    rows = read_rrd(rrd)

    def at_steps(path: str, column: str) -> dict[int, object]:
        df = rows[path].dropna(subset=[column])
        return {int(k): v for k, v in zip(df["failure"], df[column], strict=True)}

    cards = at_steps("/utterance", "TextDocument:text")
    assert sorted(cards) == list(worst["rank"]) == list(range(1, TOP + 1))
    text = at_steps("/transcript", "TextDocument:text")
    listed = at_steps("/ranking", "TextDocument:text")
    scene = at_steps("/cameras/scene", "EncodedImage:blob")
    window = at_steps("/window/utterances", "Points2D:labels")
    for r in worst.itertuples():
        log = SessionLog(r.log)
        card = str(cards[r.rank][0])
        assert card.startswith(f"**Failure {r.rank}** of the {TOP} worst · {Path(r.log).name}")
        assert f"### {r.utterance_id}:" in card
        bold = [x for x in str(text[r.rank][0]).split("\n\n") if x.startswith("**")]
        assert len(bold) == 1 and f"[{r.utterance_id}]" in bold[0]
        assert f"**▶ {r.rank}** | {Path(r.log).name} | {r.utterance_id} |" in str(listed[r.rank][0])
        end_ns = log.start_ns + round(r.end_s * 1e9)
        frames = [f for f in log.frames(["scene"]) if f.t_ns <= end_ns + 1000]
        assert bytes(np.asarray(scene[r.rank][0], np.uint8)) == frames[-1].data
        assert f"{r.utterance_id} ✗" in [str(x) for x in window[r.rank]]
    blueprint = read_blueprint(rrd)
    assert blueprint["/time_panel"]["TimePanelBlueprint:timeline"] == [TIMELINE_FAILURE]


def test_bad_options_are_one_line(mined, capsys):
    root, _, _ = mined
    for args in (
        ["--top", "0"],
        ["--out", str(root / "x.csv")],
        ["--save", str(root / "x.txt")],
        ["--workers", "-2"],
    ):
        assert main(["failures", str(root / "logs"), *args]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and "\n" not in err
