"""``mhri-replay record``: write session logs (simulate, import, export, capture,
annotate, transcribe).

Each subcommand lives in its own module and is imported only when used.
"""

from __future__ import annotations

import click

from mhri_replay.apps.lazy_group import LazyGroup

RECORD_COMMANDS = {
    "synth": (
        "mhri_replay.recorders.synth.command:synth_command",
        "Simulate sessions with the paper's structure (the benchmark corpus).",
    ),
    "import": (
        "mhri_replay.recorders.importer:import_command",
        "Import camera files, audio, a transcript and annotations into a log.",
    ),
    "faces": (
        "mhri_replay.recorders.faces_command:faces_command",
        "Find and follow the faces of a log's cameras into a new log.",
    ),
    "export": (
        "mhri_replay.recorders.export:export_command",
        "Write a log's annotations back out as CSV or ELAN .eaf.",
    ),
    "capture": (
        "mhri_replay.recorders.capture:capture_command",
        "Record live from two cameras (and a microphone) into a log.",
    ),
    "annotate": (
        "mhri_replay.recorders.annotate:annotate_command",
        "Add or replace the transcript and annotations of a log.",
    ),
    "transcribe": (
        "mhri_replay.recorders.transcribe:transcribe_command",
        "Find and recognise the speech in a log's audio, as its transcript.",
    ),
}


@click.group("record", cls=LazyGroup, commands=RECORD_COMMANDS)
def record_group() -> None:
    """Write session logs: simulate, import, export, capture, annotate, transcribe."""
