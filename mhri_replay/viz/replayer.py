"""Records drawn into .rrd files: replays, diffs, the worst failures.

The work (the method's decisions, scoring, t-SNE placement) is done in ``engine``
(``engine.replay``, ``engine.compare``, ``engine.failures``); here its records
(``engine.replay_records``, ``engine.failures.RankedFailure``) are drawn by
``viz.recording`` (one recording a session, merged into one file through
``mhri_replay.core.outputs``) and ``viz.worst`` (the worst failures, one recording).
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

from mhri_replay.core.outputs import atomic_path, check_output
from mhri_replay.engine.replay_records import SessionReplay

if TYPE_CHECKING:
    from mhri_replay.engine.compare import Comparison
    from mhri_replay.engine.failures import RankedFailure

T = TypeVar("T")


def write_rrd_parts(
    items: Sequence[T],
    out: Path,
    write: Callable[[str, T], None],
    inputs: Sequence[str | Path] = (),
    where: str = "--save",
) -> Path:
    """``write(part_path, item)`` records each item to its own .rrd; the parts are merged
    into ``out``, one recording each, through ``mhri_replay.core.outputs``. The parts live in
    a temporary folder next to ``out`` until merged, and go with it on any failure."""
    from mhri_replay.viz.viewer import merge

    real = check_output(out, inputs, where)
    with (
        tempfile.TemporaryDirectory(dir=real.parent, prefix=".mhri-replay-") as tmp,
        atomic_path(out, inputs, where) as dest,
    ):
        parts = [Path(tmp) / f"{i:03d}.rrd" for i in range(len(items))]
        for part, item in zip(parts, items, strict=True):
            write(str(part), item)
        merge(parts, dest)
    return out


def write_rrd(
    replays: Sequence[SessionReplay], out: Path, failures_only: bool = False, cameras: str = "auto"
) -> Path:
    """Write the sessions' recordings to ``out``, one recording per session; ``cameras``:
    "video" (an H.264 stream a camera), "jpeg" (the frames as logged) or "auto" (video
    for frames of 320 x 240 and larger: ``viz.video.camera_format``)."""
    from mhri_replay.viz.recording import save_session

    several = len(replays) > 1
    return write_rrd_parts(
        replays,
        out,
        lambda part, r: save_session(r, part, failures_only, several, cameras),
        [r.log.path for r in replays],
    )


def write_diff(result: Comparison, out: Path, inputs: Sequence[str | Path] = ()) -> Path:
    """One recording a session of a comparison: every method side by side against the
    truth, the disagreements flagged (``viz.recording.record_diff``)."""
    from mhri_replay.viz.recording import new_recording, record_diff, save_recording

    several = len(result.sessions) > 1

    def write(part: str, item) -> None:
        replays, diffs = item
        rec = new_recording(
            f"diff:{replays[0].recording_id}:" + ":".join(r.model for r in replays[1:])
        )
        save_recording(
            rec, part, lambda: record_diff(rec, replays, result.names, diffs, several=several)
        )

    return write_rrd_parts(result.sessions, out, write, inputs)


def write_worst(
    failures: Sequence[RankedFailure], out: Path, inputs: Sequence[str | Path] = ()
) -> Path:
    """One recording of ``failures`` (``engine.failures.replay_worst``, ranked, worst
    first), one step of the ``failure`` timeline each (``viz.worst.record_worst``)."""
    from mhri_replay.viz.recording import new_recording, save_recording
    from mhri_replay.viz.worst import record_worst

    with atomic_path(out, inputs, where="--save") as tmp:
        rec = new_recording(f"failures:{failures[0].replay.model if failures else ''}")
        save_recording(rec, str(tmp), lambda: record_worst(rec, failures))
    return out


__all__ = ["write_diff", "write_rrd", "write_rrd_parts", "write_worst"]
