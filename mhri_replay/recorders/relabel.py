"""A log with new labels: where it goes, its clock's zero, its metadata, and the rewrite.

Shared by the commands that replace a log's transcript and annotations (``record
annotate``, ``record transcribe``) and those that read them back (``record export``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from mhri_replay.core.constants import TOPIC_ANNOTATIONS, TOPIC_TRANSCRIPT
from mhri_replay.core.errors import InputError
from mhri_replay.core.outputs import check_output
from mhri_replay.logs.format import Annotation, SessionInfo, Utterance
from mhri_replay.logs.reader import SessionLog
from mhri_replay.logs.rewrite import label_messages, rewrite_log
from mhri_replay.recorders.formats.participants import Roster


def resolve_output(
    log_path: Path, out: Path | None, in_place: bool, inputs: Iterable[Path] = ()
) -> Path:
    """-o OUT or --in-place, exactly one; checked against the inputs before any work."""
    if in_place == (out is not None):
        raise InputError(
            "give -o OUT for a new log, or --in-place to replace the log",
            "--out",
            "e.g. -o annotated.mcap",
        )
    target = log_path if out is None else out
    check_output(target, [*inputs, *([] if out is None else [log_path])], "--out")
    return target


def session_zero(log: SessionLog) -> int:
    """The time the import counted from; a log not imported counts from its first message."""
    t0 = log.info.extra.get("t0_ns")
    return t0 if isinstance(t0, int) else log.start_ns


ALIASES = "aliases"  # extra key: participant id -> the other labels files use for them


def stored_aliases(info: SessionInfo) -> dict[str, list[str]]:
    """The aliases a participant list gave the log's participants (``extra["aliases"]``),
    those of participants it still has; anything malformed is ignored."""
    raw = info.extra.get(ALIASES)
    ids = {p.id for p in info.participants}
    if not isinstance(raw, dict):
        return {}
    return {
        k: [a for a in v if isinstance(a, str)]
        for k, v in raw.items()
        if k in ids and isinstance(v, list)
    }


def log_roster(log: SessionLog) -> Roster:
    """The log's participants with the aliases stored with them: what a file's speaker
    labels resolve against when no participant list is given again."""
    return Roster(list(log.info.participants), stored_aliases(log.info))


def with_aliases(extra: dict[str, Any], roster: Roster) -> dict[str, Any]:
    """``extra`` with the roster's aliases stored (none given: the key removed)."""
    out = {k: v for k, v in extra.items() if k != ALIASES}
    kept = {k: list(v) for k, v in roster.aliases.items() if v}
    if kept:
        out[ALIASES] = kept
    return out


def relabelled_info(
    log: SessionLog, t0: int, roster: Roster | None, what: dict[str, Any], key: str
) -> SessionInfo:
    """The log's session metadata with the new participants (if any) and their aliases,
    the clock's zero the labels count from, and under ``extra[key]`` what relabelled it
    and when."""
    extra = dict(log.info.extra)
    if roster:
        extra = with_aliases(extra, roster)
    extra.setdefault("t0_ns", t0)
    extra[key] = {**what, "at": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    info = replace(log.info, extra=extra)
    return replace(info, participants=tuple(roster.participants)) if roster else info


def write_labels(
    log: SessionLog,
    out: Path,
    utts: list[Utterance],
    anns: dict[str, Annotation],
    info: SessionInfo,
    inputs: list[Path],
    in_place: bool,
) -> int:
    """Replace the log's transcript and annotations; the number of messages copied."""
    report = rewrite_log(
        log,
        out,
        (TOPIC_TRANSCRIPT, TOPIC_ANNOTATIONS),
        label_messages(utts, anns),
        info,
        inputs,
        in_place,
        "--out",
    )
    SessionLog(out).labels()  # the reader's own checks, on what was written
    return report.copied
