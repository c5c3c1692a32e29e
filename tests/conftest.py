"""Shared fixtures. Tests build their data in tmp_path with the project's own writers."""

from __future__ import annotations

from pathlib import Path

import pytest
from factory import T0_NS, MadeLog, write_log  # noqa: F401  (tests import them from here)

REPO = Path(__file__).resolve().parents[1]
SAMPLE_LOGS = REPO / "mhri_replay" / "sample_logs"
REAL = REPO / "tests" / "data" / "real"  # real files made outside this project (README there)


@pytest.fixture
def repo() -> Path:
    return REPO


# --- the synthetic logs: tests/factory.py (write_log, and write_corpus for the model) -------


@pytest.fixture
def make_log():
    """``make_log(tmp_path, name="s.mcap", **write_log options) -> MadeLog``."""

    def make(folder: Path, name: str = "session.mcap", **kw) -> MadeLog:
        return write_log(Path(folder) / name, **kw)

    return make


# --- what a viewer lists for a multi-session .rrd ------------------------------------------
_PANEL_STATES = {1: "hidden", 2: "collapsed", 3: "expanded"}  # rerun's PanelState


def recordings_panel(path: Path) -> tuple[list[str], list[str]]:
    """The recordings' names as the viewer lists them, and the state of the blueprint
    panel (where that list is) in each blueprint of the file, read with Rerun's reader."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    names, states = [], []
    for store in reader.recordings():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            if chunk.entity_path == "/__properties" and "RecordingInfo:name" in batch.schema.names:
                names += [str(v[0]) for v in batch.column("RecordingInfo:name").to_pylist()]
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            if chunk.entity_path == "/blueprint_panel":
                batch = chunk.to_record_batch()
                states += [_PANEL_STATES[v[0] if isinstance(v, list) else v]
                           for v in batch.column("PanelBlueprint:state").to_pylist()]
    return names, states
