"""A log's transcript and annotations as Table III CSV or ELAN.

\b
Examples:
  mhri-replay record export mhri_replay/sample_logs/task_01.mcap --to csv -o task_01.csv
  mhri-replay record export mhri_replay/sample_logs/task_01.mcap --to eaf -o task_01.eaf

\b
Times are seconds from the session start that the import used (or the log's first
message), so the file imports back with the same videos into the same log:
  mhri-replay record import -p people.csv --scene s.mp4 --eye e.mp4 -a session.csv -o again.mcap
\b
CSV: one row per utterance: index, start, end, content, speaker, listeners, gaze,
gaze_category, respond; unannotated utterances leave listeners, gaze and respond
empty. ELAN: a transcription tier per speaker with the child tiers of the default
tier mapping (xds@, gaze@, respond@<tier>); ELAN addressee codes that came in are
written back as codes; utterances without a speaker go on the tier "unknown". A log
with audio also gets its microphone as a WAV beside the .eaf, linked from it
(session.eaf -> session.mic.wav), so that ELAN plays it under the annotations.
"""

from __future__ import annotations

import csv
from pathlib import Path

import click

from mhri_replay.core.constants import TOPIC_AUDIO
from mhri_replay.core.outputs import atomic_open, atomic_path, check_output, spreadsheet_cell
from mhri_replay.core.vocabulary import GAZE_NONE
from mhri_replay.inputs.microphone import read_audio
from mhri_replay.logs.format import Annotation, Utterance
from mhri_replay.logs.reader import SessionLog
from mhri_replay.recorders.formats.annotations import TierMapping
from mhri_replay.recorders.formats.labels import UNKNOWN_SPEAKER
from mhri_replay.recorders.relabel import session_zero

CSV_COLUMNS = (
    "index",
    "start",
    "end",
    "content",
    "speaker",
    "listeners",
    "gaze",
    "gaze_category",
    "respond",
)


def _seconds(t_ns: int, t0: int) -> str:
    d = t_ns - t0
    return f"{d / 1e9:.3f}" if d % 1_000_000 == 0 else f"{d / 1e9:.9f}"


def _unannotated(a: Annotation, name: str) -> bool:
    return name in a.extra.get("unannotated", ())


def export_csv(log: SessionLog, out: Path) -> int:
    utts, anns = log.labels()
    t0 = session_zero(log)
    with atomic_open(out, "w", [log.path], "--out", newline="", encoding="utf-8") as f:
        # LF, as every other text file the tool writes (the csv module's default is CRLF,
        # which a `sed` or `grep` on the export silently misses).
        w = csv.writer(f, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for i, u in enumerate(utts, 1):
            row = [i, _seconds(u.start_ns, t0), _seconds(u.end_ns, t0), u.text, u.speaker or ""]
            a = anns.get(u.id)
            if a is None:
                row += ["", "", "", ""]
            else:
                row += [
                    "" if _unannotated(a, "listeners") else ";".join(a.listeners) or "none",
                    "" if _unannotated(a, "gaze") else a.gaze_target,
                    a.gaze_category or "",
                    "" if _unannotated(a, "respond") else ";".join(a.respond_to) or "no",
                ]
            w.writerow([spreadsheet_cell(c) if isinstance(c, str) else c for c in row])
    return len(utts)


def _tier_of(speaker: str, anns: list[Annotation]) -> str:
    return next(
        (a.extra["tier"] for a in anns if a.speaker == speaker and "tier" in a.extra), speaker
    )


def export_eaf(log: SessionLog, out: Path) -> int:
    import pympi

    utts, anns = log.labels()
    t0 = session_zero(log)
    mapping = TierMapping()
    eaf = pympi.Elan.Eaf(author="mhri-replay")
    eaf.remove_tier("default")
    eaf.add_linguistic_type("transcription")
    eaf.add_linguistic_type("label", constraints="Symbolic_Association", timealignable=False)
    by_speaker: dict[str, list[Utterance]] = {}
    for u in utts:
        by_speaker.setdefault(u.speaker or UNKNOWN_SPEAKER, []).append(u)
    for speaker, said in by_speaker.items():
        tier = _tier_of(speaker, list(anns.values()))
        eaf.add_tier(tier, ling="transcription", part=speaker)
        children = {
            "addressee": mapping.addressee_tier.format(speaker=tier),
            "gaze": mapping.gaze_tier.format(speaker=tier),
            "respond": mapping.response_tier.format(speaker=tier),
        }
        values: dict[str, list[tuple[int, str]]] = {k: [] for k in children}
        for u in said:
            start, end = (u.start_ns - t0) // 1_000_000, (u.end_ns - t0) // 1_000_000
            eaf.add_annotation(tier, start, max(end, start + 1), u.text)
            a = anns.get(u.id)
            if a is None:
                continue
            mid = (start + max(end, start + 1)) // 2
            if not _unannotated(a, "listeners"):
                values["addressee"].append(
                    (mid, a.extra.get("addressee_code") or ";".join(a.listeners) or "none")
                )
            if not _unannotated(a, "gaze"):
                values["gaze"].append((mid, a.gaze_target or GAZE_NONE))
            if not _unannotated(a, "respond"):
                values["respond"].append((mid, ";".join(a.respond_to) or "no"))
        for kind, items in values.items():
            if items:
                eaf.add_tier(children[kind], ling="label", parent=tier, part=speaker)
                for mid, value in items:
                    eaf.add_ref_annotation(children[kind], tier, mid, value)
    if TOPIC_AUDIO in log.topics and log.topics[TOPIC_AUDIO].count:
        wav = audio_path(out)
        origin = export_audio(log, wav, t0, inputs=[log.path, out])
        # ELAN resolves the relative path first: the pair can be moved together.
        eaf.add_linked_file(
            wav.resolve().as_uri(),
            relpath=f"./{wav.name}",
            mimetype="audio/x-wav",
            time_origin=origin,
        )
    with atomic_path(out, [log.path], "--out") as tmp:
        eaf.to_file(str(tmp), pretty=True)
    return len(utts)


def audio_path(eaf: Path) -> Path:
    """Where the audio of an exported .eaf goes: beside it, named so as not to be taken
    for a recording of the user's own (session.eaf -> session.mic.wav)."""
    return eaf.with_suffix(".mic.wav")


def export_audio(log: SessionLog, wav: Path, t0: int, inputs: list[Path]) -> int | None:
    """The log's microphone as a 16-bit mono WAV whose time 0 is ``t0``, so that ELAN
    plays it under the annotations: silence before a later start, or the ELAN time
    origin (ms into the file) for an earlier one."""
    import wave

    import numpy as np

    audio = read_audio(log, sample_rate=None)
    lead = audio.start_ns - t0
    pad = np.zeros(round(lead * audio.sample_rate / 1e9) if lead > 0 else 0, np.float32)
    pcm = (np.clip(np.concatenate([pad, audio.samples]), -1, 1) * 32767).astype("<i2")
    with atomic_path(wav, inputs) as tmp, wave.open(str(tmp), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(audio.sample_rate)
        w.writeframes(pcm.tobytes())
    return round(-lead / 1e6) if lead < 0 else None


@click.command("export", help=__doc__)
@click.argument("session", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--to", "fmt", type=click.Choice(["csv", "eaf"]), required=True)
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    help="[default: the log's name with .csv or .eaf]",
)
def export_command(session: Path, fmt: str, out: Path | None) -> int:
    out = out or session.with_suffix(f".{fmt}")
    check_output(out, [session], "--out")
    log = SessionLog(session)
    n = (export_csv if fmt == "csv" else export_eaf)(log, out)
    audio = fmt == "eaf" and TOPIC_AUDIO in log.topics and log.topics[TOPIC_AUDIO].count
    click.echo(
        f"wrote {out}: {n} utterances, {len(log.annotations)} annotated"
        + (f"; its audio: {audio_path(out)}" if audio else "")
    )
    return 0
