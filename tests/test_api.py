"""The Python API (``import mhri_replay as mr``, docs/python.md): the same answers as the
commands it stands beside, a package import that stays light, and the example notebook
docs/examples/python_api.ipynb run through a real kernel (nbclient)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import mhri_replay as mr
from mhri_replay.cli import main
from mhri_replay.logs.reader import SessionLog

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "mhri_replay" / "sample_logs"
NOTEBOOK = REPO / "docs" / "examples" / "python_api.ipynb"
TALKER = REPO / "tests" / "data" / "real" / "ros2" / "talker_mcap"


def test_the_package_and_help_import_neither_torch_nor_rerun() -> None:
    code = (
        "import sys, mhri_replay as mr\n"
        "assert callable(mr.open_log) and callable(mr.evaluate)\n"
        "from mhri_replay.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "print(sorted(m for m in ('torch', 'rerun', 'pandas', 'cv2') if m in sys.modules))"
    )
    out = (
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        .stdout.strip()
        .splitlines()[-1]
    )
    assert out == "[]"


def test_a_log_as_objects_and_frames() -> None:
    log = mr.open_log(SAMPLES / "task_01.mcap")
    raw = SessionLog(SAMPLES / "task_01.mcap")
    assert log.utterances == raw.utterances and log.annotations == raw.annotations
    assert log.participants == list(raw.info.participants)
    utts = log.frame("utterances")
    assert list(utts.id) == [u.id for u in raw.utterances]
    t0 = raw.start_ns
    assert utts.start_s.tolist() == pytest.approx([(u.start_ns - t0) / 1e9 for u in raw.utterances])
    row = utts.set_index("id").loc[raw.utterances[1].id]
    ann = raw.annotations[raw.utterances[1].id]
    assert (row.listeners, row.gaze_category, row.respond) == (
        ann.listeners,
        ann.gaze_category,
        ann.respond,
    )
    assert len(log.frame("annotations")) == len(raw.annotations)
    assert set(log.frame("participants").id) == {p.id for p in raw.info.participants}
    with pytest.raises(mr.MhriError, match="no frame 'words'"):
        log.frame("words")
    assert [x.path.name for x in mr.open_logs(SAMPLES)] == sorted(
        p.name for p in SAMPLES.glob("*.mcap")
    )


@pytest.mark.parametrize(
    "models", [["default", "rule:gaze"], ["default"]], ids=["in-process", "corpus-runner"]
)
def test_evaluate_is_the_eval_command(tmp_path: Path, models: list[str]) -> None:
    """The same Table I as `mhri-replay eval --json` with the same methods (timings
    aside): the command's in-process path is the API's; a single network, which the
    command scores on its corpus runner, comes out the same."""
    ev = mr.evaluate(models, SAMPLES)
    out = tmp_path / "t.json"
    assert (
        main(
            ["eval", str(SAMPLES), *(a for m in models for a in ("--model", m)), "--json", str(out)]
        )
        == 0
    )
    table = json.loads(out.read_text())

    def accuracies(methods: dict) -> dict:
        return {m: {k: v for k, v in row.items() if " ms " not in k} for m, row in methods.items()}

    assert accuracies(ev.summary["methods"]) == accuracies(table["methods"])
    assert list(ev.table.index) == list(table["methods"])
    assert ev.table.loc["default", "AC"] == pytest.approx(table["methods"]["default"]["AC"])
    assert set(ev.rows.method) >= set(models) and ev.rows.scored.any()


def test_replay_and_import_bag(tmp_path: Path) -> None:
    from readback import read_rrd

    rec = mr.replay(SAMPLES / "task_02.mcap", model="rule:gaze", save=tmp_path / "r.rrd")
    assert rec.path == tmp_path / "r.rrd" and rec.scores is not None and len(rec.scores)
    rows = read_rrd(rec.path)
    assert len(rows["/transcript"]) == len(SessionLog(SAMPLES / "task_02.mcap").utterances)
    report = mr.import_bag(
        TALKER, tmp_path / "talker.mcap", speech_topic="/topic", blank_video="64x48@10", faces=False
    )
    assert report.utterances == 10 and any("/topic" in n for n in report.notes)
    with pytest.raises(mr.MhriError, match="not an .rrd"):
        mr.replay(SAMPLES / "task_02.mcap", save=tmp_path / "r.mp4")


def test_the_example_notebook_runs() -> None:
    import nbclient
    import nbformat

    nb = nbformat.read(NOTEBOOK, as_version=4)
    nbclient.NotebookClient(
        nb,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOK.parent)}},
    ).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    text = "\n".join(o.get("text", "") or o.get("data", {}).get("text/plain", "") for o in outputs)
    assert "Hello, world! 0" in text and "rule:gaze" in text
    assert "task_02.rrd" in text


def test_the_lazy_names_are_the_apis_own():
    """The package loads lazily exactly the names the API module exports (each list is
    spelled where it must be: the package cannot import the API to read it)."""
    import mhri_replay
    from mhri_replay import api

    assert sorted(mhri_replay._API) == sorted(api.__all__)
    assert all(getattr(mhri_replay, name) is getattr(api, name) for name in api.__all__)
