"""Find and follow the faces of a log's cameras, and store
them beside each camera (`/camera/<camera>/faces`, `foxglove.ImageAnnotations`).

\b
Examples:
  mhri-replay record faces session.mcap -o session_faces.mcap
  mhri-replay record faces session.mcap -o out.mcap --faces-assign A,B
  mhri-replay record faces session.mcap -o out.mcap \\
      --faces-assign scene=A,B --faces-assign robot_eye=B,A --faces-rate 10

\b
The log is read, never changed: the new file holds every message of the old one
byte for byte, with the face tracks added (replacing any it had). Detection runs on
key frames (--faces-rate a second) and each track's box is interpolated between them.
Tracks are assigned to the participants through the cameras' calibration when the
log has one, else by left-to-right order (--faces-assign gives that order).
"""

from __future__ import annotations

import time
from pathlib import Path

import click

from mhri_replay.core.constants import CAMERA_TOPICS
from mhri_replay.logs.reader import SessionLog
from mhri_replay.recorders.faces_pass import add_faces, face_options, face_settings, summary


@click.command("faces", help=__doc__)
@click.argument("log_path", metavar="LOG", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    required=True,
    help="The new log (never the input).",
)
@click.option(
    "--camera",
    "cameras",
    multiple=True,
    type=click.Choice(list(CAMERA_TOPICS)),
    help="Cameras to track [default: those with recorded video].",
)
@face_options
def faces_command(
    log_path: Path,
    out: Path,
    cameras: tuple[str, ...],
    faces_rate: float,
    faces_side: int,
    faces_gap: float,
    faces_assign: tuple[str, ...],
) -> int:
    settings = face_settings(faces_rate, faces_side, faces_gap, faces_assign)
    t = time.perf_counter()
    log = SessionLog(log_path)
    for w in log.warnings:
        click.echo(f"warning: {log.where}: {w}", err=True)
    found = add_faces(log, out, settings, cameras or None)
    secs = time.perf_counter() - t
    click.echo(
        f"wrote {out}: {summary(found)} in {secs:.1f} s "
        f"({log.duration_s / max(secs, 1e-9):.1f}x real time)"
    )
    return 0
