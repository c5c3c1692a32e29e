"""Add or replace the transcript and annotations of a log.

\b
Examples:
  mhri-replay record annotate session.mcap -a session.eaf -o annotated.mcap
  mhri-replay record annotate session.mcap -t session.vtt -a table3.csv -o annotated.mcap
  mhri-replay record annotate session.mcap -a table3.csv --in-place
  mhri-replay record annotate convo.mcap --respond-from-next-turn -o convo_resp.mcap
  mhri-replay record annotate capture.mcap -p people.csv -t sample.rttm -t sample.stm \\
      --offset transcript=1.5 -o annotated.mcap

\b
Reads every format `record import` reads, with the same checks: every problem is
listed with its file and line in one run and nothing is written; --force writes the
log without the utterances and annotations at fault. Times in the files count from
the session start the log was imported with (`record export` counts from it too),
else from the log's first message; --offset transcript=S moves them.
\b
Without a transcript file, annotations by index (Table III) or --respond-from-next-turn
label the log's own transcript. Cameras, audio and every other message are copied
byte for byte; the session metadata is kept, with the participants of -p if given
(their aliases kept in it: a later annotate without -p resolves them the same way).
The new log is written to -o, or with --in-place over the log itself through a
temporary file renamed over it when complete: a failure leaves the log as it was.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click

from mhri_replay.core.constants import CAMERA_TOPICS
from mhri_replay.core.errors import InputError
from mhri_replay.logs.reader import SessionLog
from mhri_replay.recorders.formats.labels import Candidate
from mhri_replay.recorders.formats.participants import load_participants
from mhri_replay.recorders.formats.problems import InputProblems, Problems
from mhri_replay.recorders.formats.transcripts import Segment
from mhri_replay.recorders.labelling import (
    LABEL_OFFSETS,
    LabelSources,
    build_labels,
    label_options,
    label_sources,
    parse_offsets,
    read_candidates,
)
from mhri_replay.recorders.relabel import (
    log_roster,
    relabelled_info,
    resolve_output,
    session_zero,
    write_labels,
)


@dataclass(frozen=True)
class AnnotateReport:
    path: Path
    utterances: int
    annotations: int
    replaced: tuple[int, int]  # the log's utterances and annotations before
    copied: int
    problems_ignored: list[str]

    def describe(self) -> str:
        return (
            f"wrote {self.path}: {self.utterances} utterances, {self.annotations} "
            f"annotations (replacing {self.replaced[0]} and {self.replaced[1]}); "
            f"{self.copied} other messages copied as they were"
        )


def video_span(log: SessionLog) -> tuple[int, int]:
    """First and last camera frame (ns): where utterances may lie."""
    stats = [log.topics[t] for t in CAMERA_TOPICS.values() if t in log.topics]
    firsts = [s.first_ns for s in stats if s.first_ns is not None]
    lasts = [s.last_ns for s in stats if s.last_ns is not None]
    return (min(firsts), max(lasts)) if firsts else (log.start_ns, log.end_ns)


def transcript_candidates(log: SessionLog, t0: int) -> list[Candidate]:
    """The log's own utterances as candidates, keeping their source and confidence."""
    return [
        Candidate(
            Segment(
                f"{log.path}: utterance {u.id}",
                (u.start_ns - t0) / 1e9,
                (u.end_ns - t0) / 1e9,
                u.speaker,
                u.text,
                u.confidence,
                u.source,
            ),
            u.start_ns,
            u.end_ns,
        )
        for u in log.utterances
    ]


def annotate_log(
    path: Path,
    src: LabelSources,
    out: Path,
    participants: Path | None = None,
    force: bool = False,
    in_place: bool = False,
) -> AnnotateReport:
    if not src.given and not src.respond_from_next_turn:
        raise InputError(
            "nothing to annotate with",
            "--transcript",
            "give a transcript (-t), annotations (-a) or --respond-from-next-turn",
        )
    log = SessionLog(path)
    problems = Problems()
    roster = load_participants(participants, problems) if participants else None
    if problems:
        raise InputProblems(problems)
    people = roster or log_roster(log)
    t0 = session_zero(log)
    existing = transcript_candidates(log, t0)
    cands, records, fmt = read_candidates(src, people, t0, problems, existing)
    utts, anns = build_labels(src, cands, records, fmt, people, video_span(log), t0, problems)
    if problems and not force:
        raise InputProblems(problems)
    if not utts:
        raise InputError("no utterance is left to write", str(out), "fix the problems listed")
    ignored = [str(p) for p in problems]
    info = relabelled_info(
        log, t0, roster, {**src.describe(), "problems_ignored": ignored}, "annotated"
    )
    before = (len(log.utterances), len(log.annotations))
    inputs = [*src.inputs(), *([participants] if participants else [])]
    copied = write_labels(log, out, utts, anns, info, inputs, in_place)
    return AnnotateReport(out, len(utts), len(anns), before, copied, ignored)


_file = click.Path(exists=True, dir_okay=False, path_type=Path)


@click.command("annotate", help=__doc__)
@click.argument("session", type=_file)
@click.option(
    "--participants",
    "-p",
    type=_file,
    help="Participant list (CSV or JSON) with the aliases the files use; it "
    "replaces the log's [default: the log's participants].",
)
@label_options
@click.option(
    "--offset",
    "offsets",
    multiple=True,
    metavar="SOURCE=SECONDS",
    help="Session time of a file's zero (transcript, annotations); repeatable.",
)
@click.option(
    "--force",
    is_flag=True,
    help="Write the log even with problems, leaving out the utterances and annotations at fault.",
)
@click.option("--out", "-o", type=click.Path(path_type=Path), help="The new log.")
@click.option("--in-place", is_flag=True, help="Replace SESSION itself (atomically).")
def annotate_command(
    session: Path,
    participants: Path | None,
    offsets: tuple[str, ...],
    force: bool,
    out: Path | None,
    in_place: bool,
    **labels: Any,
) -> int:
    src = label_sources(parse_offsets(offsets, LABEL_OFFSETS), **labels)
    target = resolve_output(
        session, out, in_place, [*src.inputs(), *([participants] if participants else [])]
    )
    report = annotate_log(session, src, target, participants, force, in_place)
    for p in report.problems_ignored:
        click.echo(f"warning: {p} (left out: --force)", err=True)
    click.echo(report.describe())
    return 0
