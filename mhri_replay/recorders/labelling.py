"""Transcript and annotation files -> checked utterances and annotations on a log's clock.

One path for ``record import`` (a new log) and ``record annotate`` (an existing log):
the files are parsed by the readers of ``formats/``, turned into candidate utterances
on the session clock, checked, linked to their annotation rows, and every problem is
collected in one ``Problems`` list with its file and line. ``label_options`` are the
command-line options that choose the files, shared by both commands.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import click

from mhri_replay.core.constants import SOURCE_ASR, SOURCE_MANUAL, TRANSCRIPT_SOURCES
from mhri_replay.core.errors import InputError
from mhri_replay.core.limits import MAX_SESSION_S, finite_in
from mhri_replay.logs.format import Annotation, Utterance
from mhri_replay.recorders.formats.annotations import (
    AnnRecord,
    TierMapping,
    read_eaf,
    read_table_csv,
)
from mhri_replay.recorders.formats.labels import (
    Candidate,
    check_utterances,
    link_annotations,
    make_annotation,
    next_turn_records,
)
from mhri_replay.recorders.formats.participants import Roster
from mhri_replay.recorders.formats.problems import Problems
from mhri_replay.recorders.formats.transcripts import (
    ASR_FORMATS,
    FORMATS,
    DialogueTiming,
    Segment,
    bounded,
    combine_turns_and_words,
    detect_format,
    read_transcript,
)

LABEL_OFFSETS = ("transcript", "annotations")


@dataclass
class LabelSources:
    """Which files give the transcript and the annotations, and how to read them.
    Offsets are seconds: where each file's zero lies on the session clock."""

    transcripts: tuple[Path, ...] = ()
    annotations: Path | None = None
    transcript_format: str | None = None
    transcript_source: str | None = None  # default: "asr" for Whisper/Google, else "manual"
    tier_mapping: TierMapping = field(default_factory=TierMapping)
    tier_mapping_file: Path | None = None  # where tier_mapping came from, if a file
    dialogue: DialogueTiming = field(default_factory=DialogueTiming)
    respond_from_next_turn: bool = False  # derive every response from who speaks next
    offsets: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.offsets) - set(LABEL_OFFSETS))
        if unknown:
            raise InputError(
                f"unknown offset source {unknown}",
                "--offset",
                f"sources here: {', '.join(LABEL_OFFSETS)}",
            )
        if self.transcript_format is not None and self.transcript_format not in FORMATS:
            raise InputError(
                f"unknown transcript format '{self.transcript_format}'",
                "--transcript-format",
                f"formats: {', '.join(FORMATS)}",
            )
        if self.transcript_source is not None and self.transcript_source not in TRANSCRIPT_SOURCES:
            raise InputError(
                f"transcript source '{self.transcript_source}' is not one of {TRANSCRIPT_SOURCES}",
                "--transcript-source",
            )
        if self.respond_from_next_turn and self.annotations is not None:
            raise InputError(
                "--respond-from-next-turn derives the annotations, and --annotations gives them",
                "--respond-from-next-turn",
                "give one of the two",
            )

    @property
    def given(self) -> bool:
        """Whether any file gives a transcript or annotations."""
        return bool(self.transcripts) or self.annotations is not None

    def offset_ns(self, source: str) -> int:
        return round(self.offsets.get(source, 0.0) * 1e9)

    def inputs(self) -> list[Path]:
        return [*self.transcripts, *([self.annotations] if self.annotations else [])]

    def files_read(self) -> list[Path]:
        """Every file read for the labels (the tier mapping too): no output may be one."""
        return [*self.inputs(), *([self.tier_mapping_file] if self.tier_mapping_file else [])]

    def describe(self) -> dict[str, Any]:
        """What went in, for the log's metadata."""
        return {
            "transcripts": [str(p) for p in self.transcripts],
            "annotations": str(self.annotations) if self.annotations else None,
            "offsets": dict(self.offsets),
            "respond_from_next_turn": self.respond_from_next_turn,
        }


def _segments(
    src: LabelSources, roster: Roster, problems: Problems
) -> tuple[list[Segment], str, list[Segment], list[AnnRecord]]:
    """(transcript segments, their format, EAF segments, annotation rows)."""
    fmts = [src.transcript_format or detect_format(p, problems) for p in src.transcripts]
    parsed = [
        read_transcript(p, problems, f, src.dialogue) if f else []
        for p, f in zip(src.transcripts, fmts, strict=True)
    ]
    segs: list[Segment] = []
    fmt = fmts[0] if fmts else "csv"
    if sorted(f or "" for f in fmts) == ["rttm", "stm"]:
        turns, words = (parsed[0], parsed[1]) if fmts[0] == "rttm" else (parsed[1], parsed[0])
        segs, fmt = combine_turns_and_words(turns, words, roster.resolve, problems), "rttm"
    elif len(parsed) == 1:
        segs = parsed[0]
    elif parsed:
        problems.add(
            str(src.transcripts[1]),
            "more than one transcript: only an RTTM with an "
            "STM go together (diarization plus words)",
        )
    eaf_segs: list[Segment] = []
    records: list[AnnRecord] = []
    if src.annotations is not None:
        if src.annotations.suffix.lower() == ".eaf":
            eaf_segs, records = read_eaf(src.annotations, src.tier_mapping, problems)
        else:
            records = read_table_csv(src.annotations, problems)
    return segs, fmt, eaf_segs, records


def _candidates(
    src: LabelSources,
    t0: int,
    segs: list[Segment],
    eaf_segs: list[Segment],
    records: list[AnnRecord],
    existing: list[Candidate] | None,
    problems: Problems,
) -> list[Candidate]:
    if src.transcripts:
        off = t0 + src.offset_ns("transcript")
        return [
            Candidate(s, off + round(s.start_s * 1e9), off + round(s.end_s * 1e9)) for s in segs
        ]
    off = t0 + src.offset_ns("annotations")
    by_where = {r.where: r for r in records}
    if eaf_segs:
        return [
            Candidate(
                s,
                off + round(s.start_s * 1e9),
                off + round(s.end_s * 1e9),
                origin=by_where.get(s.where),
            )
            for s in eaf_segs
        ]
    timed = [r for r in records if r.start_s is not None]
    if existing is not None and (not records or len(timed) < len(records)):
        return [replace(c) for c in existing]  # the log's own transcript, annotated anew
    if records and len(timed) < len(records):
        problems.add(
            str(src.annotations),
            "no transcript given, and not every row has start "
            "and end: give --transcript, or start and end columns",
        )
    kept = {
        s.where
        for s in bounded(
            [Segment(r.where, r.start_s, r.end_s, r.speaker, r.text or "") for r in timed], problems
        )
    }
    return [
        Candidate(
            Segment(r.where, r.start_s, r.end_s, r.speaker, r.text or ""),
            off + round(r.start_s * 1e9),
            off + round(r.end_s * 1e9),
            origin=r,
        )
        for r in timed
        if r.where in kept
    ]


def read_candidates(
    src: LabelSources,
    roster: Roster,
    t0: int,
    problems: Problems,
    existing: list[Candidate] | None = None,
) -> tuple[list[Candidate], list[AnnRecord], str]:
    """The utterances the files give, in start order, with their annotation rows and the
    transcript's format. ``existing`` (a log's transcript) is used when no file gives
    one: annotations by index, or responses from the next turn, then label it."""
    segs, fmt, eaf_segs, records = _segments(src, roster, problems)
    cands = sorted(
        _candidates(src, t0, segs, eaf_segs, records, existing, problems),
        key=lambda c: (c.start_ns, c.end_ns),
    )
    if not cands and not problems:
        problems.add(str((src.inputs() or ["the log"])[0]), "the transcript has no utterances")
    return cands, records, fmt


def build_labels(
    src: LabelSources,
    cands: list[Candidate],
    records: list[AnnRecord],
    fmt: str,
    roster: Roster,
    span: tuple[int, int],
    t0: int,
    problems: Problems,
) -> tuple[list[Utterance], dict[str, Annotation]]:
    """Check the candidates against the roster and the recording's ``span`` (ns), link
    and make their annotations; utterances at fault are left out (and listed)."""
    hint = "check the offsets"
    if fmt == "dialogue" and src.transcripts:
        hint = (
            f"the dialogue's times are assumed, {src.dialogue.turn_s:g} s a turn and "
            f"{src.dialogue.gap_s:g} s between turns: shorten them with --turn-seconds "
            "and --gap-seconds, or check the offsets"
        )
    check_utterances(cands, roster, span, t0, problems, hint)
    if src.respond_from_next_turn:
        records = next_turn_records(cands, roster)
    linked = link_annotations(cands, records, roster, t0 + src.offset_ns("annotations"), problems)
    utts: list[Utterance] = []
    anns: dict[str, Annotation] = {}
    source = src.transcript_source or (SOURCE_ASR if fmt in ASR_FORMATS else SOURCE_MANUAL)
    for k, c in enumerate(cands):
        uid = f"u{k + 1:04d}"
        ann = (
            make_annotation(c, uid, linked[k], roster, problems)
            if k in linked and not c.bad
            else None
        )
        if c.bad:
            continue
        utts.append(
            Utterance(
                uid,
                c.start_ns,
                c.end_ns,
                c.speaker,
                c.seg.text,
                c.seg.source or source,
                c.seg.confidence,
            )
        )
        if ann is not None:
            anns[uid] = ann
    return utts, anns


def parse_offsets(values: tuple[str, ...], known: tuple[str, ...]) -> dict[str, float]:
    """``SOURCE=SECONDS`` options -> {source: seconds}."""
    out = {}
    for v in values:
        name, _, secs = v.partition("=")
        try:
            out[name.strip()] = float(secs)
        except ValueError:
            raise InputError(
                f"'{v}' is not SOURCE=SECONDS",
                "--offset",
                f"e.g. --offset {known[0]}=0.25 (sources: {', '.join(known)})",
            ) from None
        if not finite_in(out[name.strip()], -MAX_SESSION_S, MAX_SESSION_S):
            raise InputError(
                f"offset '{v}' is out of range",
                "--offset",
                f"give seconds between -{MAX_SESSION_S} and {MAX_SESSION_S}",
            )
    unknown = sorted(set(out) - set(known))
    if unknown:
        raise InputError(
            f"unknown offset source {unknown}", "--offset", f"sources: {', '.join(known)}"
        )
    return out


def _mapping(
    path: Path | None,
    speaker_tiers: str | None,
    addressee_tier: str | None,
    codes: tuple[str, ...],
    gaze_tier: str | None,
    response_tier: str | None,
) -> TierMapping:
    base = TierMapping.from_file(path) if path else TierMapping()
    table = dict(base.addressee_codes)
    for c in codes:
        code, sep, globs = c.partition("=")
        if not sep or not code.strip():
            raise InputError(
                f"'{c}' is not CODE=ID[;ID...]",
                "--addressee-code",
                "e.g. --addressee-code C=CHI --addressee-code A='FA*;MA*'",
            )
        table[code.strip()] = [g.strip() for g in globs.split(";") if g.strip()]
    return TierMapping(
        speaker_tiers or base.speaker_tiers,
        addressee_tier or base.addressee_tier,
        table,
        gaze_tier or base.gaze_tier,
        response_tier or base.response_tier,
    )


_file = click.Path(exists=True, dir_okay=False, path_type=Path)

_OPTIONS = [
    click.option(
        "--transcript",
        "-t",
        "transcripts",
        type=_file,
        multiple=True,
        help="Transcript: .vtt .srt .rttm .stm .json (Whisper/Google) .csv .txt "
        "(dialogue lines); an .rttm and an .stm may be given together.",
    ),
    click.option(
        "--transcript-format",
        type=click.Choice(FORMATS),
        help="Format of the transcript, when its extension does not tell.",
    ),
    click.option(
        "--transcript-source",
        type=click.Choice(TRANSCRIPT_SOURCES),
        help="Where the transcript came from [default: asr for Whisper/Google, else manual].",
    ),
    click.option(
        "--annotations", "-a", type=_file, help="Annotations: Table III CSV or ELAN .eaf."
    ),
    click.option(
        "--turn-seconds",
        type=float,
        default=DialogueTiming.turn_s,
        show_default=True,
        help="Dialogue transcripts (no times): the assumed length of a turn.",
    ),
    click.option(
        "--gap-seconds",
        type=float,
        default=DialogueTiming.gap_s,
        show_default=True,
        help="Dialogue transcripts: the assumed silence between turns.",
    ),
    click.option(
        "--respond-from-next-turn",
        is_flag=True,
        help="Annotate the response from who speaks next: a human utterance followed "
        "by the robot's is answered (respond to that human), any other is not.",
    ),
    click.option("--tier-mapping", type=_file, help="ELAN tier mapping (JSON or TOML)."),
    click.option("--speaker-tiers", metavar="REGEX", help="ELAN tiers holding utterances."),
    click.option(
        "--addressee-tier", metavar="TEMPLATE", help="ELAN addressee tier, e.g. xds@{speaker}."
    ),
    click.option(
        "--addressee-code",
        "codes",
        multiple=True,
        metavar="CODE=ID[;ID]",
        help="Addressee code -> participants (globs allowed); repeatable.",
    ),
    click.option("--gaze-tier", metavar="TEMPLATE", help="ELAN gaze tier, e.g. gaze@{speaker}."),
    click.option("--response-tier", metavar="TEMPLATE", help="ELAN response tier."),
]


def label_options(command: Callable) -> Callable:
    """The options that choose and read the transcript and annotation files; the command
    takes them as keyword arguments and passes them on to ``label_sources``."""
    for option in reversed(_OPTIONS):
        command = option(command)
    return command


def label_sources(
    offsets: dict[str, float],
    *,
    transcripts: tuple[Path, ...],
    transcript_format: str | None,
    transcript_source: str | None,
    annotations: Path | None,
    turn_seconds: float,
    gap_seconds: float,
    respond_from_next_turn: bool,
    tier_mapping: Path | None,
    speaker_tiers: str | None,
    addressee_tier: str | None,
    codes: tuple[str, ...],
    gaze_tier: str | None,
    response_tier: str | None,
) -> LabelSources:
    return LabelSources(
        transcripts=transcripts,
        annotations=annotations,
        transcript_format=transcript_format,
        transcript_source=transcript_source,
        tier_mapping=_mapping(
            tier_mapping, speaker_tiers, addressee_tier, codes, gaze_tier, response_tier
        ),
        tier_mapping_file=tier_mapping,
        dialogue=DialogueTiming(turn_seconds, gap_seconds),
        respond_from_next_turn=respond_from_next_turn,
        offsets=offsets,
    )
