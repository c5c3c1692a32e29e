"""``diff`` of two differently seeded checkpoints, against a direct computation."""

from __future__ import annotations

import json
import subprocess

import pytest
from conftest import recordings_panel, write_log
from rerun.chunk import RrdReader
from scipy.stats import binomtest
from tiny_models import tiny_corpus, train_tiny

from mhri_replay.cli import main
from mhri_replay.engine.compare import McNemar, compare_methods
from mhri_replay.engine.evaluate import score_session
from mhri_replay.engine.methods import as_method
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.checkpoint import load_checkpoint
from mhri_replay.model.predict import predict_log
from mhri_replay.viz.replayer import write_diff
from mhri_replay.viz.viewer import rerun_cli


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    root = tmp_path_factory.mktemp("diff")
    corpus = tiny_corpus(root / "corpus")
    a = train_tiny(corpus, root / "a.pt", seed=0, epochs=1)
    b = train_tiny(corpus, root / "b.pt", seed=1, epochs=10, lr=3e-3)
    logs = [
        write_log(root / f"eval_{k}.mcap", seconds=12, seed=40 + k, utterance_s=1.0).path
        for k in range(2)
    ]
    return root, a, b, logs


def direct(model_path, logs) -> dict[tuple[str, str], tuple[str, bool]]:
    """(session, utterance) -> (response decision, right?) straight from the model."""
    model = load_checkpoint(model_path)
    out = {}
    for path in logs:
        log = SessionLog(path)
        df = score_session(log, list(predict_log(model, log)))
        out.update(
            {
                (s, u): (p, bool(c))
                for s, u, p, c in zip(
                    df.session, df.utterance_id, df.response_pred, df.correct, strict=True
                )
            }
        )
    return out


@pytest.mark.slow
def test_disagreements_and_mcnemar_match_a_direct_computation(pair):
    root, a, b, logs = pair
    out = root / "diff.rrd"
    result = compare_methods([as_method(load_checkpoint(a)), as_method(load_checkpoint(b))], logs)
    write_diff(result, out)
    da, db = direct(a, logs), direct(b, logs)
    assert da.keys() == db.keys() and len(result.rows) == len(da)
    disagree = {k for k in da if da[k][0] != db[k][0]}
    assert disagree, "the two checkpoints should differ somewhere"
    pairs = zip(result.disagreements.session, result.disagreements.utterance_id, strict=True)
    assert set(pairs) == disagree
    a_only = sum(da[k][1] and not db[k][1] for k in da)
    b_only = sum(db[k][1] and not da[k][1] for k in da)
    assert (result.mcnemar.a_only, result.mcnemar.b_only) == (a_only, b_only)
    expected_p = binomtest(a_only, a_only + b_only, 0.5).pvalue if a_only + b_only else 1.0
    assert result.mcnemar.p_value == pytest.approx(expected_p, rel=1e-12)
    d = result.to_dict()
    assert d["right"]["a"] + d["right"]["b"] + d["right"]["neither"] == len(disagree)
    assert d["tables"]["a"]["AC"] == pytest.approx(100 * sum(c for _, c in da.values()) / len(da))

    # The recording: one per log, the disagreements flagged, verified by Rerun's CLI.
    reader = RrdReader(out)
    assert len(reader.recordings()) == len(logs)
    names, states = recordings_panel(out)  # every session in the open recordings list
    assert [n.split(" ")[0] for n in names] == [p.stem for p in logs], names
    assert all(n.endswith(": a vs b") for n in names) and states == ["expanded"] * len(logs)
    flagged = 0
    for store in reader.recordings():
        for chunk in reader.stream(store=store):
            if chunk.entity_path.startswith("/disagreements/"):
                flagged += chunk.num_rows
    assert flagged >= len(disagree)  # unscored (robot) utterances may disagree as well
    proc = subprocess.run([rerun_cli(), "rrd", "verify", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_mcnemar_without_discordant_pairs_is_one():
    assert McNemar(0, 0).p_value == 1.0
    assert McNemar(6, 0).p_value == pytest.approx(2 * 0.5**6)


@pytest.mark.slow
def test_json_for_scripts(pair, capsys):
    root, a, b, logs = pair
    out = root / "cli.rrd"
    assert (
        main(
            [
                "diff",
                "--model",
                str(a),
                "--model",
                str(b),
                *map(str, logs),
                "--save",
                str(out),
                "--json",
            ]
        )
        == 0
    )
    d = json.loads(capsys.readouterr().out)
    assert d["models"] == ["a", "b"] and d["recording"] == str(out) and out.is_file()
    assert d["disagreements"] == len(d["utterances"])
    m = d["mcnemar"]
    n = m["a_only"] + m["b_only"]
    assert m["p_value"] == pytest.approx(binomtest(m["a_only"], n, 0.5).pvalue if n else 1.0)


@pytest.mark.slow
def test_text_report(pair, capsys):
    root, a, b, logs = pair
    assert (
        main(
            [
                "diff",
                "--model",
                str(a),
                "--model",
                str(b),
                str(logs[0]),
                "--save",
                str(root / "t.rrd"),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "AC (G != L)" in text and "disagreements:" in text and "exact McNemar" in text


@pytest.mark.slow
def test_needs_two_models(pair, capsys):
    _, a, _, logs = pair
    assert main(["diff", "--model", str(a), str(logs[0])]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "two or more" in err[0]
