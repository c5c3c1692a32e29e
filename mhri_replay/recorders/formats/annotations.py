"""Annotation readers: the paper's Table III as CSV, and ELAN .eaf through a tier mapping.

Both give ``AnnRecord``s that still name people as the file does; the importer
resolves them through the participant list and links them to utterances.

Table III CSV: one row an utterance, columns (case and spaces do not matter)::

    index,content,speaker,listeners,gaze,respond
    1,Hello robot,A,robot,robot,no
    2,Hi! What can I do for you?,robot,A;B,A,no
    3,Where is the lab?,B,robot,robot,B

``index`` is the utterance's 1-based place in the transcript (ordered by start);
``listeners`` and ``respond`` are lists of ids split by ``;``, ``,``, ``+`` or spaces;
``respond`` ``no`` (or ``none``, ``-``) means the robot does not take the next turn;
``gaze`` is an id or ``none``; ``listeners`` ``none`` is nobody in particular. An
empty cell is "not annotated" (the annotation's ``extra.unannotated`` names it); a row
whose listeners, gaze and respond are all empty has no annotation. Optional columns:
``start`` and ``end`` (seconds; then the CSV is a transcript too), ``gaze_category``
(else derived, see ``vocabulary.gaze_category``).

ELAN: ``TierMapping`` says which tiers hold utterances and which child tiers hold
the addressees, gaze and response; its defaults read ACLEW/ChildProject files (one
transcription tier per speaker, addressee codes in ``xds@<speaker>``).
"""

from __future__ import annotations

import csv
import fnmatch
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from mhri_replay.core.errors import InputError
from mhri_replay.core.vocabulary import (
    GAZE_CATEGORIES,
    GAZE_NONE,
)
from mhri_replay.logs.format import loads_json
from mhri_replay.recorders.formats.problems import Problems, csv_rows, read_input_text
from mhri_replay.recorders.formats.transcripts import Segment, bounded, parse_time

_SPLIT = re.compile(r"[;,+\s]+")
_NO = {"", "no", "none", "-", "0", "false", "n"}

# Header spellings accepted for each Table III column.
COLUMNS = {
    "index": ("index", "idx", "#", "no"),
    "content": ("content", "text", "utterance"),
    "speaker": ("speaker",),
    "listeners": ("listeners", "listener", "addressees", "addressee"),
    "gaze": ("gaze", "gaze target", "gaze_target"),
    "respond": (
        "respond",
        "respond decision",
        "respond_decision",
        "response",
        "respond to",
        "respond_to",
    ),
    "start": ("start", "start_s"),
    "end": ("end", "end_s"),
    "gaze_category": ("gaze_category", "gaze category"),
}
REQUIRED_COLUMNS = ("index", "content", "speaker", "listeners", "gaze", "respond")

# ACLEW addressee ("xds") codes: T/C child, A adult, B both, P pet, O other, U unsure.
# Values are glob patterns over the file's speaker labels; the speaker is left out.
ACLEW_ADDRESSEE_CODES: dict[str, list[str]] = {
    "T": ["CHI"],
    "C": ["CHI"],
    "A": ["FA*", "MA*", "UA*"],
    "B": ["*"],
    "P": [],
    "O": [],
    "U": [],
}


@dataclass(frozen=True)
class AnnRecord:
    where: str
    index: int | None  # 1-based place in the transcript, when the file gives it
    start_s: float | None
    end_s: float | None
    speaker: str | None  # the file's label
    text: str | None
    listeners: tuple[str, ...]  # labels
    gaze: str | None  # label or "none"; None when the file does not annotate gaze
    gaze_category: str | None  # as given; None to derive it
    respond_to: tuple[str, ...] | None  # labels; () no response; None when not annotated
    extra: dict[str, Any] = field(default_factory=dict, compare=False)
    annotated: bool = True  # False: a CSV row that only gives the transcript


@dataclass
class TierMapping:
    """How ELAN tiers map to the log's utterance and annotation fields.

    Templates take ``{speaker}``, the id of the speaker's tier. A child tier's value
    belongs to the utterance it refers to (symbolic tiers) or that it overlaps most
    (time-aligned tiers).
    """

    speaker_tiers: str = r"[^@]+"
    """Regex over tier ids (whole id) of the top-level tiers that hold utterances. A named
    group ``speaker`` gives the speaker's label; else the tier id is the label."""
    addressee_tier: str = "xds@{speaker}"
    """Listeners: a code of ``addressee_codes`` or ids split by ``;``, ``,``, ``+`` or spaces."""
    addressee_codes: dict[str, list[str]] = field(
        default_factory=lambda: {k: list(v) for k, v in ACLEW_ADDRESSEE_CODES.items()}
    )
    """Code -> glob patterns over the file's speaker labels (ACLEW's by default)."""
    gaze_tier: str = "gaze@{speaker}"
    """Gaze target: an id or ``none``."""
    response_tier: str = "respond@{speaker}"
    """Whom the robot answers after the utterance: ids, or ``no``."""

    def __post_init__(self) -> None:
        for name in ("speaker_tiers", "addressee_tier", "gaze_tier", "response_tier"):
            if not isinstance(getattr(self, name), str):
                given = type(getattr(self, name)).__name__
                raise InputError(
                    f"{name} must be a string, not {given}",
                    "tier mapping",
                    "see docs/import.md, 'Tier mapping'",
                )
        if not isinstance(self.addressee_codes, dict) or not all(
            isinstance(k, str) and isinstance(v, list) and all(isinstance(g, str) for g in v)
            for k, v in self.addressee_codes.items()
        ):
            raise InputError(
                "addressee_codes must map codes to lists of participant patterns",
                "tier mapping",
                'e.g. {"C": ["CHI"], "A": ["FA*", "MA*"]}',
            )
        try:
            re.compile(self.speaker_tiers)
        except re.error as e:
            raise InputError(
                f"speaker_tiers '{self.speaker_tiers}' is not a regex ({e})",
                "tier mapping",
                "see docs/import.md, 'Tier mapping'",
            ) from None
        for name in ("addressee_tier", "gaze_tier", "response_tier"):
            template = getattr(self, name)
            try:
                template.format(speaker="X")
            except (KeyError, IndexError, ValueError):
                raise InputError(
                    f"{name} '{template}' may only use the placeholder {{speaker}}",
                    "tier mapping",
                    "e.g. 'xds@{speaker}'",
                ) from None

    @classmethod
    def from_file(cls, path: Path) -> TierMapping:
        """A mapping from JSON or TOML with any of the fields above."""
        problems = Problems()
        text = read_input_text(path, problems, "tier mapping", "utf-8")
        if text is None:
            raise InputError(
                next(iter(problems)).what, str(path), "give a JSON or TOML file; see docs/import.md"
            )
        try:
            if path.suffix.lower() == ".toml":
                import tomllib

                data = tomllib.loads(text)
            else:
                data = loads_json(text)
        except (ValueError, RecursionError) as e:
            raise InputError(
                f"cannot read the tier mapping ({e or 'nested too deeply'})",
                str(path),
                "give a JSON or TOML file; see docs/import.md",
            ) from None
        if not isinstance(data, dict):
            raise InputError(
                "the tier mapping must be an object of keys",
                str(path),
                "see docs/import.md, 'Tier mapping'",
            )
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(
                f"unknown tier mapping keys {unknown}",
                str(path),
                f"known keys: {', '.join(sorted(known))}",
            )
        return cls(**data)


def split_ids(value: str) -> tuple[str, ...]:
    return tuple(x for x in _SPLIT.split(value.strip()) if x)


def _respond(value: str) -> tuple[str, ...] | None:
    """() for no response, the ids otherwise; None for a bare yes (who is missing)."""
    v = value.strip()
    if v.lower() in _NO:
        return ()
    if v.lower() in ("yes", "y", "1", "true"):
        return None
    return split_ids(v)


def read_table_csv(path: Path, problems: Problems) -> list[AnnRecord]:
    text = read_input_text(path, problems, "annotation file")
    if text is None:
        return []
    reader = csv.reader(text.splitlines())
    header = next(csv_rows(reader, str(path), problems), [])
    col: dict[str, int] = {}
    for i, h in enumerate(header):
        h = " ".join(h.strip().lower().replace("_", " ").split())
        for name, spellings in COLUMNS.items():
            if h in {s.replace("_", " ") for s in spellings}:
                col.setdefault(name, i)
    missing = [c for c in REQUIRED_COLUMNS if c not in col]
    if missing:
        problems.add(
            f"{path}:1",
            f"missing column{'s' * (len(missing) > 1)} "
            f"{', '.join(missing)} (Table III columns: {', '.join(REQUIRED_COLUMNS)})",
        )
        return []
    out = []
    for row in csv_rows(reader, str(path), problems):
        where = f"{path}:{reader.line_num}"
        if not any(c.strip() for c in row):
            continue
        get = {name: (row[i].strip() if i < len(row) else "") for name, i in col.items()}
        try:
            index = int(get["index"])
        except ValueError:
            problems.add(where, f"index '{get['index']}' is not a whole number")
            continue
        times = None, None
        if get.get("start") or get.get("end"):
            try:
                times = parse_time(get.get("start", "")), parse_time(get.get("end", ""))
            except ValueError:
                problems.add(
                    where, f"start '{get.get('start')}' or end '{get.get('end')}' is not a time"
                )
                continue
        category = get.get("gaze_category") or None
        if category is not None and category not in GAZE_CATEGORIES:
            problems.add(
                where,
                f"gaze_category '{category}' is not one of "
                f"{', '.join(GAZE_CATEGORIES)} (or leave it empty)",
            )
            continue
        annotated = any(get[c] for c in ("listeners", "gaze", "respond"))
        respond_to = _respond(get["respond"]) if get["respond"] else ()
        if respond_to is None:
            problems.add(
                where,
                f"respond '{get['respond']}' says yes but not to whom: give the "
                "ids the robot answers, e.g. 'A' or 'A;B'",
            )
            continue
        listeners = () if get["listeners"].lower() in _NO else split_ids(get["listeners"])
        gaze = None if not get["gaze"] else GAZE_NONE if get["gaze"].lower() in _NO else get["gaze"]
        out.append(
            AnnRecord(
                where,
                index,
                times[0],
                times[1],
                get["speaker"] or None,
                get["content"],
                listeners,
                gaze,
                category,
                respond_to if get["respond"] else None,
                {} if get["listeners"] else {"unannotated": ["listeners"]},
                annotated=annotated,
            )
        )
    return out


def _annotation_lines(text: str) -> dict[str, int]:
    """ANNOTATION_ID -> 1-based line, so that problems in an .eaf name their line."""
    lines = {}
    for n, line in enumerate(text.splitlines(), 1):
        for m in re.finditer(r'ANNOTATION_ID="([^"]+)"', line):
            lines[m.group(1)] = n
    return lines


@dataclass
class _Eaf:
    """An ELAN file as pympi reads it, with the line of each annotation for problems."""

    path: Path
    eaf: Any  # pympi.Elan.Eaf
    lines: dict[str, int]

    def where(self, aid: str) -> str:
        return f"{self.path}:{self.lines.get(aid, '?')}"

    def seconds(self, slot: str) -> float | None:
        v = self.eaf.timeslots.get(slot)
        try:
            return None if v is None else parse_time(v / 1000.0)
        except (TypeError, ValueError, OverflowError):  # a 300-digit TIME_VALUE
            return None  # reported as unaligned: no usable time

    def child_values(
        self, template: str, tid: str, spans: dict[str, tuple[float, float]]
    ) -> dict[str, tuple[str, str]]:
        """utterance annotation id -> (value, where) from the child tier, if it exists: a
        reference to the utterance, or the aligned annotation that overlaps it most."""
        child = template.format(speaker=tid)
        if child not in self.eaf.tiers:
            return {}
        aligned, refs, _attrs, _order = self.eaf.tiers[child]
        out = {
            ref: (str(v or "").strip(), self.where(aid)) for aid, (ref, v, *_rest) in refs.items()
        }
        for aid, (s1, s2, v, *_rest) in aligned.items():
            a, b = self.seconds(s1), self.seconds(s2)
            if a is None or b is None:
                continue
            best = max(spans, key=lambda u: min(b, spans[u][1]) - max(a, spans[u][0]), default=None)
            if best is not None and min(b, spans[best][1]) > max(a, spans[best][0]):
                out[best] = (str(v or "").strip(), self.where(aid))
        return out


def _hierarchy_ok(doc: _Eaf, problems: Problems) -> bool:
    """Every PARENT_REF names a tier, and following parents ends at a top-level tier: a
    tier in a cycle, or under a missing parent, would drop its utterances unseen."""
    parents = {tid: attrs.get("PARENT_REF") for tid, (_a, _r, attrs, _o) in doc.eaf.tiers.items()}
    ok = True
    for tid in parents:
        chain, cur = [tid], parents[tid]
        while cur is not None:
            if cur not in parents:
                problems.add(
                    str(doc.path),
                    f"tier '{tid}' has the parent '{cur}', which is not "
                    "a tier of the file; fix the tier's parent in ELAN",
                )
                ok = False
                break
            if cur in chain:
                problems.add(
                    str(doc.path),
                    "the tier parents form a cycle ("
                    f"{' -> '.join([*chain[chain.index(cur) :], cur])}); give the tiers "
                    "a top-level parent in ELAN",
                )
                ok = False
                break
            chain.append(cur)
            cur = parents[cur]
    return ok


def _speaker_tiers(doc: _Eaf, mapping: TierMapping, problems: Problems) -> dict[str, str]:
    """Top-level tiers that match ``speaker_tiers``: tier id -> speaker label."""
    pattern = re.compile(mapping.speaker_tiers)
    out: dict[str, str] = {}
    for tid, (_aligned, _refs, attrs, _order) in doc.eaf.tiers.items():
        m = pattern.fullmatch(tid)
        if m and "PARENT_REF" not in attrs:
            out[tid] = m.groupdict().get("speaker") or tid
    if not out:
        problems.add(
            str(doc.path),
            f"no tier matches speaker_tiers '{mapping.speaker_tiers}' "
            f"(tiers: {', '.join(doc.eaf.tiers)})",
        )
    return out


def _tier_segments(
    doc: _Eaf, tid: str, label: str, segments: list[Segment], problems: Problems
) -> dict[str, tuple[float, float]]:
    """A speaker tier's utterances appended to ``segments``; annotation id -> (start, end)."""
    spans: dict[str, tuple[float, float]] = {}
    for aid, (s1, s2, value, *_rest) in doc.eaf.tiers[tid][0].items():
        start, end = doc.seconds(s1), doc.seconds(s2)
        if start is None or end is None:
            problems.add(
                doc.where(aid),
                f"annotation {aid} on tier {tid} has a time slot "
                "without a time (unaligned); align it in ELAN",
            )
            continue
        spans[aid] = (start, end)
        segments.append(Segment(doc.where(aid), start, end, label, str(value or "").strip()))
    return spans


def _listeners(
    value: str, label: str, labels: list[str], mapping: TierMapping, extra: dict[str, Any]
) -> tuple[str, ...]:
    """The addressees an addressee tier's value names: an addressee code spread over the
    file's speakers (noted in ``extra``), else participant ids."""
    # A speaker of the file is named as such, also where it spells a code
    # (participants A and B against ACLEW's A "adult" and B "both").
    if value in mapping.addressee_codes and value not in labels:
        extra["addressee_code"] = value
        globs = mapping.addressee_codes[value]
        listeners = tuple(
            lb for lb in labels if lb != label and any(fnmatch.fnmatchcase(lb, g) for g in globs)
        )
        return listeners + tuple(
            g for g in globs if not any(c in g for c in "*?[") and g not in labels and g != label
        )
    if value.lower() not in _NO:
        # Not a code: participant ids, checked against the list by the importer.
        return split_ids(value)
    return ()


def _tier_records(
    doc: _Eaf,
    tid: str,
    label: str,
    labels: list[str],
    spans: dict[str, tuple[float, float]],
    mapping: TierMapping,
    problems: Problems,
) -> list[AnnRecord]:
    """An annotation for every utterance of a speaker tier that a child tier annotates."""
    addressees = doc.child_values(mapping.addressee_tier, tid, spans)
    gazes = doc.child_values(mapping.gaze_tier, tid, spans)
    responses = doc.child_values(mapping.response_tier, tid, spans)
    records = []
    for aid, (start, end) in spans.items():
        if aid not in addressees and aid not in gazes and aid not in responses:
            continue
        extra: dict[str, Any] = {"tier": tid}
        listeners: tuple[str, ...] = ()
        if aid not in addressees:
            extra["unannotated"] = ["listeners"]
        else:
            listeners = _listeners(addressees[aid][0], label, labels, mapping, extra)
        gaze = gazes[aid][0] if aid in gazes else None
        if gaze is not None and gaze.lower() in _NO:
            gaze = GAZE_NONE
        respond_to: tuple[str, ...] | None = None
        if aid in responses:
            respond_to = _respond(responses[aid][0])
            if respond_to is None:
                problems.add(
                    responses[aid][1],
                    f"response '{responses[aid][0]}' says yes "
                    "but not to whom: give the ids the robot answers",
                )
                continue
        records.append(
            AnnRecord(
                doc.where(aid),
                None,
                start,
                end,
                label,
                None,
                listeners,
                gaze,
                None,
                respond_to,
                extra,
            )
        )
    return records


def read_eaf(
    path: Path, mapping: TierMapping, problems: Problems
) -> tuple[list[Segment], list[AnnRecord]]:
    """Utterances from the speaker tiers, and an annotation for every utterance that
    one of the mapped child tiers annotates."""
    import pympi

    text = read_input_text(path, problems, "ELAN file", "utf-8")
    if text is None:
        return [], []
    try:
        eaf = pympi.Elan.Eaf(str(path))  # pympi takes a path: the file checked just above
    except Exception as e:  # pympi passes on XML and file errors as they come
        problems.add(str(path), f"not an ELAN file pympi can read ({type(e).__name__}: {e})")
        return [], []
    doc = _Eaf(path, eaf, _annotation_lines(text))
    if not _hierarchy_ok(doc, problems):
        return [], []
    speaker_tiers = _speaker_tiers(doc, mapping, problems)
    labels = sorted(set(speaker_tiers.values()))
    segments: list[Segment] = []
    records: list[AnnRecord] = []
    for tid, label in speaker_tiers.items():
        spans = _tier_segments(doc, tid, label, segments, problems)
        records += _tier_records(doc, tid, label, labels, spans, mapping, problems)
    return bounded(segments, problems), records
