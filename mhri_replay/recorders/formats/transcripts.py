"""Transcript readers: WebVTT, SRT, NIST RTTM (+ STM), Whisper JSON, Google STT JSON, CSV,
plain dialogue lines.

Each reader turns a file into ``Segment`` records: times in seconds from the file's
own zero, the speaker as the file names it (resolved to a participant later, through
the participant list), the text, and ``where`` (file:line, or file: JSON path) for
problem reports. Readers report what they cannot parse to ``Problems`` and go on.

Speakers, per format:
- WebVTT / SRT: a voice tag ``<v Diane>Hello</v>`` or a prefix ``Diane: Hello``;
- RTTM: the speaker field of ``SPEAKER`` lines (a diarization: no words);
- STM: the speaker field; given together with an RTTM, the RTTM's turns are the
  utterances and each STM segment's words go to the turn of the same participant
  that it overlaps most (``combine_turns_and_words``);
- Whisper: a segment's ``speaker`` (as whisperX writes it), else unknown;
- Google STT: the words' ``speakerTag`` (v1) or ``speakerLabel`` (v2), as a string;
  consecutive words of one speaker form an utterance, split at pauses of
  ``GOOGLE_PAUSE_S`` or more;
- CSV: columns ``start, end, speaker, text`` (``speaker`` optional); times in seconds
  or ``[HH:]MM:SS.mmm``;
- dialogue: one ``Speaker: text`` line a turn and no times; a ``#`` starts a comment
  (the mpgt files' dialogue acts and goals). Times are assumed (``DialogueTiming``):
  turn k starts at k * (turn + gap) seconds.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mhri_replay.core.errors import InputError
from mhri_replay.core.limits import (
    MAX_LABEL_CHARS,
    MAX_SESSION_S,
    MAX_UTTERANCE_CHARS,
    MAX_UTTERANCES,
)
from mhri_replay.logs.format import loads_json
from mhri_replay.recorders.formats.problems import Problems, csv_rows, read_input_text

GOOGLE_PAUSE_S = 1.0  # a pause this long between one speaker's words starts a new utterance
FORMATS = ("vtt", "srt", "rttm", "stm", "whisper", "google", "csv", "dialogue")
ASR_FORMATS = ("whisper", "google")  # machine transcripts: logged with source "asr"

_VOICE = re.compile(r"<v(?:\.[\w.-]+)*\s+([^>]+)>")
_TAG = re.compile(r"</?[^>]+>")
_PREFIX = re.compile(r"^\s*([A-Za-z][\w.' -]{0,31}?)\s*:\s+(\S.*)$", re.DOTALL)
_COMMENT = re.compile(r"(^|\s)#.*$")  # a dialogue line's comment: '#' at the start or after a space


@dataclass(frozen=True)
class Segment:
    where: str
    start_s: float
    end_s: float
    speaker: str | None  # the label the file uses
    text: str
    confidence: float | None = None
    source: str | None = None  # an utterance's own source (a log's transcript kept as it is)


def parse_time(value: Any) -> float:
    """Seconds from ``12.5``, ``"12.5"``, ``"00:01:02.500"``, ``"01:02,5"``, ``"1.400s"``
    or ``{"seconds": 1, "nanos": 400000000}``; ValueError otherwise, also for a time
    that is not finite, negative, past ``MAX_SESSION_S`` or too large for a float (an
    integer of hundreds of digits)."""
    try:
        t = _seconds(value)
    except OverflowError:
        raise ValueError("a time too large for a number") from None
    if not math.isfinite(t) or t < 0:
        raise ValueError(value)
    if t > MAX_SESSION_S:
        raise ValueError(f"{value} is past the {MAX_SESSION_S} s a session may last")
    return t


def _seconds(value: Any) -> float:
    if isinstance(value, bool):
        raise ValueError(value)
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, dict):
        return float(value.get("seconds", 0)) + float(value.get("nanos", 0)) / 1e9
    s = str(value).strip().replace(",", ".")
    s = s[:-1] if s.endswith("s") else s
    parts = s.split(":")
    if not 1 <= len(parts) <= 3 or any(not p for p in parts):
        raise ValueError(value)
    t = 0.0
    for p in parts:
        t = t * 60 + float(p)
    return t


def split_speaker(text: str) -> tuple[str | None, str]:
    """(speaker, text) from a cue's text: a voice tag, else a ``Name:`` prefix."""
    m = _VOICE.search(text)
    if m:
        return m.group(1).strip(), " ".join(_TAG.sub("", text).split())
    plain = " ".join(_TAG.sub("", text).split())
    m = _PREFIX.match(plain)
    if m:
        return m.group(1).strip(), m.group(2).strip()
    return None, plain


def _cue_segments(
    path: Path, text: str, problems: Problems, cues: Iterable[tuple[Any, Any, str | None, str]]
) -> list[Segment]:
    """The segments of subtitle cues (start, end, speaker, text), in file order; each is
    placed at its timing line (``-->``): cue k's line is the k-th."""
    lines = [i + 1 for i, line in enumerate(text.splitlines()) if "-->" in line]
    out = []
    for k, (start, end, speaker, body) in enumerate(cues):
        where = f"{path}:{lines[k] if k < len(lines) else '?'}"
        try:
            start_s, end_s = parse_time(start), parse_time(end)
        except ValueError as e:
            problems.add(where, f"cue time is not usable ({e})")
            continue
        out.append(Segment(where, start_s, end_s, speaker, body))
    return out


def _read(path: Path, problems: Problems) -> str | None:
    return read_input_text(path, problems, "transcript")


def read_vtt(path: Path, problems: Problems) -> list[Segment]:
    import io

    import webvtt

    text = _read(path, problems)
    if text is None:
        return []
    try:
        captions = list(webvtt.from_buffer(io.StringIO(text)))
    except Exception as e:  # webvtt raises several error types on bad files
        problems.add(f"{path}:1", f"not a WebVTT file webvtt-py can read ({e})")
        return []
    return _cue_segments(
        path,
        text,
        problems,
        (
            (
                cap.start,
                cap.end,
                *(
                    (cap.voice.strip(), " ".join(cap.text.split()))
                    if cap.voice
                    else split_speaker(cap.raw_text)
                ),
            )
            for cap in captions
        ),
    )


def read_srt(path: Path, problems: Problems) -> list[Segment]:
    import srt

    text = _read(path, problems)
    if text is None:
        return []
    try:
        subs = list(srt.parse(text))
    except srt.SRTParseError as e:
        line = text[: getattr(e, "actual_start", 0)].count("\n") + 1
        problems.add(f"{path}:{line}", f"not an SRT file the srt library can read ({e})")
        return []
    return _cue_segments(
        path,
        text,
        problems,
        (
            (sub.start.total_seconds(), sub.end.total_seconds(), *split_speaker(sub.content))
            for sub in subs
        ),
    )


def read_rttm(path: Path, problems: Problems) -> list[Segment]:
    """``SPEAKER file chan start duration <NA> <NA> speaker <NA> <NA>``; other types skipped."""
    text = _read(path, problems)
    out = []
    for n, line in enumerate((text or "").splitlines(), 1):
        f = line.split()
        if not f or f[0].startswith((";", "#")) or f[0] != "SPEAKER":
            continue
        if len(f) < 8:
            problems.add(f"{path}:{n}", f"SPEAKER line has {len(f)} fields, RTTM has 10")
            continue
        try:
            start, dur = parse_time(f[3]), parse_time(f[4])
        except ValueError:
            problems.add(f"{path}:{n}", f"start '{f[3]}' or duration '{f[4]}' is not a time")
            continue
        out.append(Segment(f"{path}:{n}", start, start + dur, f[7], ""))
    return out


def read_stm(path: Path, problems: Problems) -> list[Segment]:
    """``file channel speaker start end [<label>] text``; ``;;`` lines are comments."""
    text = _read(path, problems)
    out = []
    for n, line in enumerate((text or "").splitlines(), 1):
        if not line.strip() or line.lstrip().startswith(";;"):
            continue
        f = line.split(maxsplit=5)
        if len(f) < 5:
            problems.add(
                f"{path}:{n}",
                f"STM line has {len(f)} fields, expected 'file channel speaker start end text'",
            )
            continue
        try:
            start, end = parse_time(f[3]), parse_time(f[4])
        except ValueError:
            problems.add(f"{path}:{n}", f"start '{f[3]}' or end '{f[4]}' is not a time")
            continue
        words = f[5] if len(f) > 5 else ""
        if words.startswith("<"):
            words = words.split(">", 1)[1] if ">" in words else ""
        words = words.strip()
        if words == "ignore_time_segment_in_scoring":
            continue
        out.append(Segment(f"{path}:{n}", start, end, f[2], words))
    return out


def _load_json(path: Path, problems: Problems) -> Any:
    text = _read(path, problems)
    if text is None:
        return None
    try:
        return loads_json(text)
    except json.JSONDecodeError as e:
        problems.add(f"{path}:{e.lineno}", f"not valid JSON ({e.msg})")
    except (ValueError, RecursionError) as e:
        problems.add(str(path), f"not usable JSON ({e or 'nested too deeply'})")
    return None


def read_whisper(path: Path, problems: Problems) -> list[Segment]:
    data = _load_json(path, problems)
    if data is None:
        return []
    if not isinstance(data, dict) or not isinstance(data.get("segments"), list):
        problems.add(str(path), "Whisper JSON needs a 'segments' list")
        return []
    out = []
    for i, s in enumerate(data["segments"]):
        where = f"{path}: segments[{i}]"
        if not isinstance(s, dict):
            problems.add(where, "a segment must be a JSON object")
            continue
        try:
            start, end = parse_time(s["start"]), parse_time(s["end"])
        except (KeyError, TypeError, ValueError):
            problems.add(
                where, f"segment needs numeric 'start' and 'end' (seconds, at most {MAX_SESSION_S})"
            )
            continue
        lp = s.get("avg_logprob")
        # A log-probability is at most 0; anything above is clipped to a confidence of 1.
        conf = (
            math.exp(min(0.0, lp))
            if isinstance(lp, int | float) and not isinstance(lp, bool) and math.isfinite(lp)
            else None
        )
        speaker = s.get("speaker")
        out.append(
            Segment(
                where,
                start,
                end,
                str(speaker) if speaker is not None else None,
                str(s.get("text", "")).strip(),
                conf,
            )
        )
    return out


def _word_times(w: dict) -> tuple[float, float]:
    start = next(
        (w[k] for k in ("startTime", "startOffset", "start_time", "start_offset") if k in w), 0
    )
    end = next(w[k] for k in ("endTime", "endOffset", "end_time", "end_offset") if k in w)
    return parse_time(start), parse_time(end)


def _word_speaker(w: dict) -> str | None:
    for k in ("speakerTag", "speakerLabel", "speaker_tag", "speaker_label"):
        if w.get(k) not in (None, "", 0):
            return str(w[k])
    return None


def _speaker_runs(
    words: list[tuple[str, float, float, str | None, str, float | None]],
) -> list[list[tuple[str, float, float, str | None, str, float | None]]]:
    """Consecutive words of one speaker, split at pauses of GOOGLE_PAUSE_S or more."""
    runs: list[list] = []
    for w in words:
        if runs and w[3] == runs[-1][-1][3] and w[1] - runs[-1][-1][2] < GOOGLE_PAUSE_S:
            runs[-1].append(w)
        else:
            runs.append([w])
    return runs


def confidence(value: Any) -> float | None:
    """A confidence in [0, 1] as given, else None (a file's NaN, 7 or "high")."""
    ok = isinstance(value, int | float) and not isinstance(value, bool) and 0 <= value <= 1
    return float(value) if ok else None


def read_google(path: Path, problems: Problems) -> list[Segment]:
    data = _load_json(path, problems)
    if data is None:
        return []
    results = data.get("results") if isinstance(data, dict) else None
    if not isinstance(results, list):
        problems.add(str(path), "Google Speech-to-Text JSON needs a 'results' list")
        return []
    if not all(isinstance(r, dict) for r in results):
        problems.add(str(path), "every entry of 'results' must be a JSON object")
        return []
    alts = [
        r["alternatives"][0]
        if isinstance(r.get("alternatives"), list) and r["alternatives"]
        else {}
        for r in results
    ]
    if not all(
        isinstance(a, dict)
        and isinstance(a.get("words", []), list)
        and all(isinstance(w, dict) for w in a.get("words", []))
        for a in alts
    ):
        problems.add(
            str(path),
            "every result's first alternative must be an object whose 'words' are objects",
        )
        return []
    # With diarization the last result carries every word with its speaker.
    diarized = [i for i, a in enumerate(alts) if any(_word_speaker(w) for w in a.get("words", []))]
    out: list[Segment] = []
    for i in diarized[-1:] or range(len(results)):
        words = []
        for j, w in enumerate(alts[i].get("words", [])):
            where = f"{path}: results[{i}].alternatives[0].words[{j}]"
            try:
                start, end = _word_times(w)
            except (StopIteration, TypeError, ValueError):
                problems.add(where, "word needs 'startTime' and 'endTime' like \"1.400s\"")
                continue
            words.append(
                (
                    where,
                    start,
                    end,
                    _word_speaker(w) if diarized else None,
                    str(w.get("word", "")),
                    confidence(w.get("confidence")),
                )
            )
        for run in _speaker_runs(words):
            confs = [c for *_, c in run if c is not None]
            out.append(
                Segment(
                    run[0][0],
                    run[0][1],
                    run[-1][2],
                    run[0][3],
                    " ".join(w[4] for w in run),
                    sum(confs) / len(confs) if confs else confidence(alts[i].get("confidence")),
                )
            )
        if not words and alts[i].get("transcript") and "resultEndTime" in results[i]:
            # No word times: the result spans from the previous result's end to its own.
            try:
                end = parse_time(results[i]["resultEndTime"])
            except (TypeError, ValueError):
                problems.add(f"{path}: results[{i}]", 'resultEndTime is not a time like "4.5s"')
                continue
            out.append(
                Segment(
                    f"{path}: results[{i}]",
                    out[-1].end_s if out else 0.0,
                    end,
                    None,
                    str(alts[i]["transcript"]).strip(),
                    confidence(alts[i].get("confidence")),
                )
            )
    return out


def read_csv(path: Path, problems: Problems) -> list[Segment]:
    text = _read(path, problems)
    if text is None:
        return []
    reader = csv.DictReader(text.splitlines())
    try:
        header = [h.strip().lower() for h in reader.fieldnames or []]
    except csv.Error as e:
        problems.add(f"{path}:1", f"cannot read the CSV header ({e})")
        return []
    missing = [c for c in ("start", "end", "text") if c not in header]
    if missing:
        problems.add(
            f"{path}:1",
            f"missing column{'s' * (len(missing) > 1)} {', '.join(missing)} "
            "(a transcript CSV has start, end, speaker, text)",
        )
        return []
    reader.fieldnames = header
    out = []
    for row in csv_rows(reader, str(path), problems):
        where = f"{path}:{reader.line_num}"
        try:
            start, end = parse_time(row["start"]), parse_time(row["end"])
        except (TypeError, ValueError):
            problems.add(where, f"start '{row['start']}' or end '{row['end']}' is not a time")
            continue
        speaker = (row.get("speaker") or "").strip() or None
        out.append(Segment(where, start, end, speaker, (row.get("text") or "").strip()))
    return out


@dataclass(frozen=True)
class DialogueTiming:
    """Assumed times of a dialogue transcript, which has none.

    The defaults give an mpgt turn (median 7 words, mean 9) about the length it takes
    at a conversational 2.5-3 words a second, and a gap a little longer than the 0.2 s
    typical between human turns (a robot takes longer to answer). Every turn gets the
    same length: the model then cannot learn who speaks from invented durations.
    """

    turn_s: float = 2.5
    gap_s: float = 0.5

    def __post_init__(self) -> None:
        for name, value, lo in (("turn", self.turn_s, 0.05), ("gap", self.gap_s, 0.0)):
            if not math.isfinite(value) or not lo <= value <= 600:
                raise InputError(
                    f"{name} length {value} s is out of range",
                    f"--{name}-seconds",
                    f"give {lo:g} to 600 seconds",
                )


def read_dialogue(
    path: Path, problems: Problems, timing: DialogueTiming = DialogueTiming()
) -> list[Segment]:
    """``Speaker: text`` a line, in order; blank lines and ``#`` comments skipped."""
    text = _read(path, problems)
    out: list[Segment] = []
    for n, line in enumerate((text or "").splitlines(), 1):
        body = _COMMENT.sub("", line).strip()
        if not body:
            continue
        m = _PREFIX.match(body)
        if m is None:
            # Where, not what: a file given by mistake (a key file) is not echoed.
            problems.add(
                f"{path}:{n}",
                "the line is not a 'Speaker: text' turn (its text "
                "is not shown); a dialogue transcript has one turn a line",
            )
            continue
        start = len(out) * (timing.turn_s + timing.gap_s)
        out.append(
            Segment(
                f"{path}:{n}", start, start + timing.turn_s, m.group(1).strip(), m.group(2).strip()
            )
        )
    return out


def detect_format(path: Path, problems: Problems) -> str | None:
    ext = path.suffix.lower().lstrip(".")
    if ext in ("vtt", "srt", "rttm", "stm", "csv"):
        return ext
    if ext == "txt":
        return "dialogue"
    if ext == "json":
        data = _load_json(path, problems)
        if isinstance(data, dict) and "segments" in data:
            return "whisper"
        if isinstance(data, dict) and "results" in data:
            return "google"
        if data is not None:
            problems.add(
                str(path),
                "JSON is neither Whisper output ('segments') nor Google "
                "Speech-to-Text output ('results')",
            )
        return None
    problems.add(
        str(path),
        f"unknown transcript format '.{ext}' (known: .vtt, .srt, .rttm, "
        ".stm, .json, .csv, .txt); give --transcript-format",
    )
    return None


READERS: dict[str, Callable[[Path, Problems], list[Segment]]] = {
    "vtt": read_vtt,
    "srt": read_srt,
    "rttm": read_rttm,
    "stm": read_stm,
    "whisper": read_whisper,
    "google": read_google,
    "csv": read_csv,
}


def read_transcript(
    path: Path,
    problems: Problems,
    fmt: str | None = None,
    timing: DialogueTiming = DialogueTiming(),
) -> list[Segment]:
    fmt = fmt or detect_format(path, problems)
    if fmt == "dialogue":
        return bounded(read_dialogue(path, problems, timing), problems)
    return bounded(READERS[fmt](path, problems), problems) if fmt else []


def bounded(segs: list[Segment], problems: Problems) -> list[Segment]:
    """The segments within the limits of a log (docs/import.md, 'Limits'); each one past
    them is a problem at its line. Times are already at most ``MAX_SESSION_S`` each."""
    out = []
    for s in segs:
        if s.end_s > MAX_SESSION_S:
            problems.add(
                s.where, f"ends at {s.end_s:.0f} s, past the {MAX_SESSION_S} s a session may last"
            )
        elif len(s.text) > MAX_UTTERANCE_CHARS:
            problems.add(
                s.where,
                f"the text has {len(s.text):,} characters, over the "
                f"{MAX_UTTERANCE_CHARS:,} of an utterance",
            )
        elif s.speaker is not None and len(s.speaker) > MAX_LABEL_CHARS:
            problems.add(
                s.where,
                f"the speaker label has {len(s.speaker):,} characters, over {MAX_LABEL_CHARS}",
            )
        else:
            out.append(s)
    if len(out) > MAX_UTTERANCES:
        problems.add(
            out[MAX_UTTERANCES].where, f"more than {MAX_UTTERANCES:,} utterances: split the session"
        )
        out = out[:MAX_UTTERANCES]
    return out


def combine_turns_and_words(
    turns: list[Segment],
    words: list[Segment],
    resolve: Callable[[str], str | None],
    problems: Problems,
) -> list[Segment]:
    """Diarization turns (RTTM) with the words of a transcript (STM): each word segment
    goes to the turn of the same participant that it overlaps most."""
    texts: list[list[tuple[float, str]]] = [[] for _ in turns]
    owners = [resolve(t.speaker) if t.speaker else None for t in turns]
    for w in words:
        who = resolve(w.speaker) if w.speaker else None
        best, best_overlap = None, 0.0
        for k, t in enumerate(turns):
            overlap = min(t.end_s, w.end_s) - max(t.start_s, w.start_s)
            if owners[k] == who and overlap > best_overlap:
                best, best_overlap = k, overlap
        if best is None:
            problems.add(
                w.where,
                f"words of '{w.speaker}' ({w.start_s:.2f}-{w.end_s:.2f} s) "
                "overlap no diarization turn of the same participant",
            )
            continue
        texts[best].append((w.start_s, w.text))
    return [
        Segment(
            t.where,
            t.start_s,
            t.end_s,
            t.speaker,
            " ".join(x for _, x in sorted(texts[k]) if x),
            t.confidence,
        )
        for k, t in enumerate(turns)
    ]
