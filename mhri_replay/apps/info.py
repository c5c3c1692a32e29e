"""What a log holds, and what looks wrong in it.

\b
Examples:
  mhri-replay info mhri_replay/sample_logs/task_01.mcap
  mhri-replay info --json mhri_replay/sample_logs/task_01.mcap
  mhri-replay info robot_bag/        a ROS bag: its topics, and the line that imports it
"""

from __future__ import annotations

import json
from bisect import bisect_left, bisect_right
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import click

from mhri_replay.core.constants import CAMERA_TOPICS, ROBOT_ID, ROLE_ROBOT
from mhri_replay.core.errors import LogError, printable
from mhri_replay.core.vocabulary import GAZE_CATEGORY_NAMES
from mhri_replay.logs.format import Annotation
from mhri_replay.logs.reader import Recovery, SessionLog

# A camera gap longer than this many frame periods is reported.
GAP_FRAMES = 3.0
# Longest line of a report: names and warnings come from the file.
MAX_LINE_CHARS = 1000


@dataclass
class LogReport:
    path: str
    session_id: str
    scenario: str
    participants: list[dict[str, Any]]
    duration_s: float
    size_bytes: int
    topics: list[dict[str, Any]]
    utterances: int
    annotated: int
    labels: dict[str, dict[str, int]]
    warnings: list[str] = field(default_factory=list)
    recovery: Recovery | None = None  # set when the log had no usable summary

    def incomplete_error(self) -> LogError | None:
        """The error a log without a usable summary counts as, after its report."""
        if self.recovery is None:
            return None
        what = self.recovery.describe(self.duration_s)
        lead = "the log has no summary" if self.recovery.complete else "the recording is cut off"
        return LogError(
            f"{lead}: {what}",
            self.path,
            "its whole chunks were read; `mhri-replay recover` writes a finished log",
        )


# A camera that starts or ends this long (and more than GAP_FRAMES frames) away from the
# session's start or end is reported: a short clip in a long session shows no picture
# for the rest of it.
LATE_EDGE_S = 1.0


def camera_span_warnings(
    name: str, first_s: float, last_s: float, duration_s: float, period_s: float
) -> list[str]:
    """Warnings for a camera whose frames (first and last, seconds into the session) begin
    long after the session's start or end long before its end."""
    edge = max(LATE_EDGE_S, GAP_FRAMES * period_s)
    out = []
    if first_s > edge:
        out.append(
            f"{name} starts {first_s:.2f} s into the session: the replay shows no frame before it"
        )
    if duration_s - last_s > edge:
        out.append(
            f"{name} ends at {last_s:.2f} s, {duration_s - last_s:.2f} s before the "
            f"session ({duration_s:.2f} s): the replay shows no frame after it"
        )
    return out


def inspect_log(path: str | Path) -> LogReport:
    log = SessionLog(path)
    warnings = list(log.warnings)
    utts, anns = log.labels()
    robots = {ROBOT_ID, *(p.id for p in log.info.participants if p.role == ROLE_ROBOT)}
    # Video gaps and utterances with no frames: one streaming pass over the cameras,
    # keeping only the capture times.
    times: dict[str, list[int]] = {c: [] for c in CAMERA_TOPICS}
    periods = {c.name: 1e9 / c.fps for c in log.info.cameras if c.fps > 0}
    for frame in log.frames():
        seen = times.setdefault(frame.camera, [])
        period = periods.get(frame.camera, 1e8)
        if seen and frame.t_ns - seen[-1] > GAP_FRAMES * period:
            warnings.append(
                f"gap in {CAMERA_TOPICS.get(frame.camera, frame.camera)}: no frame "
                f"for {(frame.t_ns - seen[-1]) / 1e9:.2f} s from "
                f"{log.rel_s(seen[-1]):.2f} s"
            )
        seen.append(frame.t_ns)
    for camera, ts in times.items():
        if not ts:
            warnings.append(f"{CAMERA_TOPICS.get(camera, camera)} holds no frames")
            continue
        warnings += camera_span_warnings(
            CAMERA_TOPICS.get(camera, camera),
            log.rel_s(ts[0]),
            log.rel_s(ts[-1]),
            log.duration_s,
            periods.get(camera, 1e8) / 1e9,
        )
    for u in utts:
        if not any(
            bisect_right(ts, u.end_ns) > bisect_left(ts, u.start_ns) for ts in times.values()
        ):
            warnings.append(
                f"utterance '{u.id}' ({log.rel_s(u.start_ns):.2f}-"
                f"{log.rel_s(u.end_ns):.2f} s) has no video frames"
            )
    if not anns:
        warnings.append("no annotations: replay will show predictions alone")
    else:
        missing = [u.id for u in utts if u.id not in anns]
        if missing:
            warnings.append(f"{len(missing)} utterances have no annotation (first: {missing[0]})")
    labels = {
        "speaker": Counter(a.speaker for a in anns.values()),
        "gaze_category": Counter(gaze_label(a, robots) for a in anns.values()),
        "respond": Counter(
            ("yes: " + "+".join(a.respond_to)) if a.respond else "no" for a in anns.values()
        ),
        "listeners": Counter("+".join(a.listeners) or "(none)" for a in anns.values()),
    }
    return LogReport(
        path=str(path),
        session_id=log.info.session_id,
        scenario=log.info.scenario,
        participants=[
            {"id": p.id, "role": p.role, "name": p.name, "position": list(p.position)}
            for p in log.info.participants
        ],
        duration_s=log.duration_s,
        size_bytes=log.size,
        topics=[
            {"topic": t.topic, "schema": t.schema, "count": t.count, "rate_hz": round(t.rate_hz, 2)}
            for t in sorted(log.topics.values(), key=lambda t: t.topic)
        ],
        utterances=len(utts),
        annotated=len(anns),
        labels={k: dict(sorted(v.items(), key=lambda kv: -kv[1])) for k, v in labels.items()},
        warnings=warnings,
        recovery=log.recovery,
    )


def gaze_label(a: Annotation, robots: set[str]) -> str:
    """How ``info`` counts an annotation's gaze category: the robot's turns have none;
    a human turn without one was not annotated for gaze (a dialogue transcript)."""
    if a.speaker in robots:
        return "robot utterance"
    if a.gaze_category is None:
        return "no gaze annotation"
    return GAZE_CATEGORY_NAMES.get(a.gaze_category, a.gaze_category)


def format_report(r: LogReport) -> str:
    lines = [
        f"{r.path}",
        f"  session {r.session_id or '(no id)'} · {r.scenario} · {r.duration_s:.1f} s · "
        f"{r.size_bytes / 1e6:.2f} MB",
        "  participants:",
    ]
    for p in r.participants:
        x, y, z = p["position"]
        lines.append(f"    {p['id']:<8} {p['role']:<6} {p['name']:<12} at ({x:+.2f}, {y:+.2f}) m")
    lines.append("  topics:")
    for t in r.topics:
        lines.append(
            f"    {t['topic']:<30} {t['schema']:<26} {t['count']:>6} msgs {t['rate_hz']:>7.2f} Hz"
        )
    lines.append(f"  utterances: {r.utterances} ({r.annotated} annotated)")
    for name, counts in r.labels.items():
        if counts:
            lines.append(
                f"    {name + ':':<15} " + ", ".join(f"{k} {v}" for k, v in counts.items())
            )
    if r.warnings:
        lines.append(f"  warnings ({len(r.warnings)}):")
        lines.extend(f"    ! {w}" for w in r.warnings)
    else:
        lines.append("  warnings: none")
    # Names, ids and warnings come from the file: escape what a terminal would act on.
    return "\n".join(printable(line, MAX_LINE_CHARS) for line in lines)


def format_bag(r: dict[str, Any]) -> str:
    """A ROS bag's report: what it is, its topics with their types and counts, and the
    ``record import --bag`` line that would import it."""
    from datetime import datetime, timezone

    start = (
        datetime.fromtimestamp(r["start_ns"] / 1e9, timezone.utc).isoformat(timespec="seconds")
        if r["start_ns"]
        else "-"
    )
    lines = [
        r["path"],
        f"  {r['kind']} · {r['duration_s']:.1f} s from {start} · {r['messages']} messages",
        "  topics:",
    ]
    lines += [f"    {t['topic']:<40} {t['type']:<40} {t['count']:>6} msgs" for t in r["topics"]]
    lines += ["  import it with:", f"    {r['import']}"]
    return "\n".join(printable(line, MAX_LINE_CHARS) for line in lines)


@click.command("info", help=__doc__)
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the reports as JSON.")
def info_command(logs: tuple[Path, ...], as_json: bool) -> int:
    from mhri_replay.logs.reader import find_logs
    from mhri_replay.recorders.formats.bag import bag_report
    from mhri_replay.recorders.formats.bag_files import is_bag

    bags = [bag_report(p) for p in logs if is_bag(p)]
    rest = [p for p in logs if not is_bag(p)]
    reports = [inspect_log(p) for p in find_logs(rest)] if rest else []
    if as_json:
        click.echo(json.dumps([*bags, *(report_dict(r) for r in reports)], indent=2))
    else:
        click.echo(
            "\n\n".join([*(format_bag(b) for b in bags), *(format_report(r) for r in reports)])
        )
    # A log read only up to its last whole chunk is shown, then counted as an error.
    errors = [e for e in (r.incomplete_error() for r in reports) if e is not None]
    for e in errors:
        click.echo(f"error: {e}", err=True)
    return errors[0].exit_code if errors else 0


def report_dict(r: LogReport) -> dict[str, Any]:
    d = {k: v for k, v in r.__dict__.items() if k != "recovery"}
    d["truncated"] = r.recovery is not None and not r.recovery.complete
    return d
