"""From parsed files to checked log records: utterances and their annotations.

The importer's readers give ``Segment``s and ``AnnRecord``s that name people as the
files do. Here they are resolved through the participant list, checked (times,
overlaps, the video's span) and linked: an annotation row belongs to the utterance it
came from (ELAN, a CSV that is its own transcript), else to the utterance at its
index (Table III), else to the utterance of its speaker that it overlaps most.
Every problem goes to ``Problems`` with the file and line it is about.
"""

from __future__ import annotations

from dataclasses import dataclass

from mhri_replay.core.constants import ROLE_ROBOT
from mhri_replay.core.vocabulary import GAZE_NONE, gaze_category
from mhri_replay.logs.format import Annotation
from mhri_replay.logs.reader import RECORDING_SLACK_NS
from mhri_replay.recorders.formats.annotations import AnnRecord
from mhri_replay.recorders.formats.participants import Roster
from mhri_replay.recorders.formats.problems import Problems
from mhri_replay.recorders.formats.transcripts import Segment

# The label of utterances whose speaker is not known (export's ELAN tier for them): it
# names no participant unless the participant list says otherwise.
UNKNOWN_SPEAKER = "unknown"


@dataclass
class Candidate:
    """An utterance before it is checked; ``origin`` is the annotation row it came from."""

    seg: Segment
    start_ns: int
    end_ns: int
    speaker: str | None = None
    origin: AnnRecord | None = None
    bad: bool = False


def check_utterances(
    cands: list[Candidate],
    roster: Roster,
    span: tuple[int, int],
    t0: int,
    problems: Problems,
    outside_hint: str = "check the offsets",
) -> None:
    """Speakers resolved, times checked against the session and the video's ``span``;
    a candidate at fault is marked bad. ``outside_hint``: what to do about an utterance
    outside the video (a dialogue's times are assumed: its turn and gap lengths)."""
    lo, hi = span
    last_of: dict[str, Candidate] = {}
    for c in cands:
        rel = f"{(c.start_ns - t0) / 1e9:.2f}-{(c.end_ns - t0) / 1e9:.2f} s"
        if c.seg.speaker is not None:
            c.speaker = roster.resolve(c.seg.speaker)
            if c.speaker is None and c.seg.speaker != UNKNOWN_SPEAKER:
                problems.add(
                    c.seg.where,
                    f"unknown participant '{c.seg.speaker}' (the list "
                    f"has {', '.join(roster.labels())}); add it or an alias",
                )
                c.bad = True
        if c.end_ns < c.start_ns:
            problems.add(c.seg.where, f"times are reversed: ends before it starts ({rel})")
            c.bad = True
        elif c.start_ns < t0:
            problems.add(c.seg.where, f"starts before the session ({rel}); check the offsets")
            c.bad = True
        elif c.start_ns < lo - RECORDING_SLACK_NS or c.end_ns > hi + RECORDING_SLACK_NS:
            problems.add(
                c.seg.where,
                f"utterance ({rel}) lies outside the video "
                f"({(lo - t0) / 1e9:.2f}-{(hi - t0) / 1e9:.2f} s); {outside_hint}",
            )
            c.bad = True
        if c.speaker is not None and not c.bad:
            prev = last_of.get(c.speaker)
            if prev is not None and c.start_ns < prev.end_ns:
                problems.add(
                    c.seg.where,
                    f"overlaps the previous utterance of '{c.speaker}' at {prev.seg.where} ({rel})",
                )
            if prev is None or c.end_ns > prev.end_ns:
                last_of[c.speaker] = c


def link_annotations(
    cands: list[Candidate],
    records: list[AnnRecord],
    roster: Roster,
    off_ns: int,
    problems: Problems,
) -> dict[int, AnnRecord]:
    """Candidate position -> its annotation row: by origin, else index, else overlap."""
    linked: dict[int, AnnRecord] = {}
    by_origin = {id(c.origin): k for k, c in enumerate(cands) if c.origin is not None}
    for r in records:
        if not r.annotated:
            continue
        k = by_origin.get(id(r))
        if k is None and r.index is not None:
            if not 1 <= r.index <= len(cands):
                problems.add(
                    r.where,
                    f"index {r.index} is not an utterance of the transcript (it has {len(cands)})",
                )
                continue
            k = r.index - 1
        elif k is None and r.start_s is not None:
            who = roster.resolve(r.speaker or "")
            a, b = off_ns + round(r.start_s * 1e9), off_ns + round(r.end_s * 1e9)
            overlaps = [
                (min(c.end_ns, b) - max(c.start_ns, a), j)
                for j, c in enumerate(cands)
                if c.speaker == who
            ]
            best = max(overlaps, default=(0.0, None))
            if best[1] is None or best[0] <= 0:
                problems.add(
                    r.where, "annotation overlaps no utterance of its speaker in the transcript"
                )
                continue
            k = best[1]
        if k is None:
            continue
        if k in linked:
            problems.add(
                r.where, f"utterance {k + 1} is annotated again (first at {linked[k].where})"
            )
            continue
        linked[k] = r
    return linked


def next_turn_records(cands: list[Candidate], roster: Roster) -> list[AnnRecord]:
    """The response of every utterance from who speaks next in the source transcript: a
    human utterance followed by one of the robot's is one the robot answered (respond to
    that human); anything else is not. The next turn is the source's, whether or not it
    is kept in the log (one outside the video still says that the robot answered); where
    its speaker is not known the response is not annotated. Listeners and gaze are not
    annotated. Run after ``check_utterances`` (speakers resolved); the candidates are in
    start order."""
    robots = {p.id for p in roster.participants if p.role == ROLE_ROBOT}
    out = []
    for pos, c in enumerate(cands):
        if c.bad or c.speaker is None:
            continue
        following = cands[pos + 1] if pos + 1 < len(cands) else None
        if following is not None and following.speaker is None and c.speaker in roster.humans:
            continue  # who spoke next is not known: nor is the response
        answered = (
            c.speaker in roster.humans and following is not None and following.speaker in robots
        )
        out.append(
            AnnRecord(
                c.seg.where,
                pos + 1,
                None,
                None,
                c.seg.speaker,
                None,
                (),
                None,
                None,
                (c.speaker,) if answered else (),
                {"derived": "respond from the next turn", "unannotated": ["listeners"]},
            )
        )
    return out


def make_annotation(
    c: Candidate, uid: str, r: AnnRecord, roster: Roster, problems: Problems
) -> Annotation | None:
    ok = True

    def ids(labels: tuple[str, ...], role: str) -> tuple[str, ...]:
        nonlocal ok
        out = []
        for lb in labels:
            pid = roster.resolve(lb)
            if pid is None:
                problems.add(
                    r.where,
                    f"{role} '{lb}' is not a participant "
                    f"(the list has {', '.join(roster.labels())})",
                )
                ok = False
            elif pid not in out:
                out.append(pid)
        return tuple(out)

    speaker = roster.resolve(r.speaker) if r.speaker else c.speaker
    if r.speaker and speaker is None:
        problems.add(r.where, f"speaker '{r.speaker}' is not a participant")
        return None
    if speaker != c.speaker or speaker is None:
        problems.add(
            r.where,
            f"speaker '{r.speaker}' differs from the transcript's "
            f"'{c.seg.speaker}' at {c.seg.where}",
        )
        return None
    if (
        r.text is not None
        and " ".join(r.text.split()).casefold() != " ".join(c.seg.text.split()).casefold()
    ):
        problems.add(
            r.where,
            f"content '{r.text}' differs from the transcript's '{c.seg.text}' at {c.seg.where}",
        )
        ok = False
    listeners = ids(r.listeners, "listener")
    gaze = (
        GAZE_NONE
        if r.gaze in (None, GAZE_NONE)
        else (ids((r.gaze,), "gaze target") or (GAZE_NONE,))[0]
    )
    respond_to = ids(r.respond_to or (), "respond")
    for pid in respond_to:
        if pid not in roster.humans:
            problems.add(r.where, f"the robot can only respond to humans, not '{pid}'")
            ok = False
    if not ok:
        return None
    robot = any(p.id == speaker and p.role == ROLE_ROBOT for p in roster.participants)
    category = (
        None
        if robot
        else r.gaze_category or (gaze_category(gaze, listeners) if r.gaze is not None else None)
    )
    extra = dict(r.extra)
    unannotated = [
        *r.extra.get("unannotated", ()),
        *(f for f, v in (("gaze", r.gaze), ("respond", r.respond_to)) if v is None),
    ]
    if unannotated:
        extra["unannotated"] = unannotated
    return Annotation(uid, speaker, listeners, gaze, category, bool(respond_to), respond_to, extra)
