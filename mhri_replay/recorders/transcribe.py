"""The speech in a log's audio, as its transcript, with who spoke.

\b
Examples:
  mhri-replay record transcribe capture.mcap -o transcribed.mcap
  mhri-replay record transcribe capture.mcap --in-place --speakers 3
  mhri-replay record transcribe capture.mcap --engine pocketsphinx -o transcribed.mcap

\b
Voice activity detection (Silero VAD) finds the speech in /audio/mic. The engine
recognises it offline: Whisper base (the default) through faster-whisper, its
weights from their wheels (whisper-small where its wheels hold the whole model), or
pocketsphinx (the small fallback), or a local Whisper folder (faster-whisper:FOLDER;
whisper:FOLDER through transformers, extra hf). Whisper's words are cut into utterances at pauses
and where the voice changes.
Every utterance gets a speaker and a confidence: by voice (a diarization of
Resemblyzer's speaker embeddings into at most --speakers voices, default 8, each voice
taken only where the audio earns it and the transcript hears it),
by face where the log has face tracks (whose mouth moves while the VAD hears speech),
both fused where it has both. Voices map to the tracked participants; without face
tracks they are new participants S1..SN (named by -p people.csv where a row's id or
alias is S1...). The log keeps only the people it found: the humans whose face
tracks it has and the voices it heard (a capture's placeholders A and B go). The replay
flags attributions below --low-confidence. Utterances have source "asr" and the
engine's confidence; what the engine returns is kept as it is, empty text included.
The log's transcript and its annotations (which belong to the old utterances) are
replaced; everything else is copied byte for byte. `record export --to eaf` then
gives the file to correct in ELAN, and `record annotate` brings the corrections back.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import click
import numpy as np

from mhri_replay.core.constants import ROLE_HUMAN, SOURCE_ASR
from mhri_replay.core.errors import InputError
from mhri_replay.core.limits import MAX_PARTICIPANTS
from mhri_replay.inputs.microphone import Audio, read_audio
from mhri_replay.inputs.vad import Vad, VadConfig
from mhri_replay.logs.format import Participant, SessionInfo, Utterance
from mhri_replay.logs.reader import SessionLog
from mhri_replay.recorders.asr import DEFAULT_ENGINE, ENGINES, Recogniser, Word, load_engine
from mhri_replay.recorders.formats.participants import Roster, load_participants
from mhri_replay.recorders.formats.problems import InputProblems, Problems
from mhri_replay.recorders.relabel import (
    relabelled_info,
    resolve_output,
    session_zero,
    stored_aliases,
    with_aliases,
    write_labels,
)
from mhri_replay.recorders.speakers import (
    Mouths,
    SpeakerConfig,
    VoiceEncoder,
    Voices,
    fuse,
    mouths,
    voices,
)

PAUSE_S = 0.5  # a silence between words this long ends an utterance
FACE_MARGIN_S = 0.15  # a word's mouths are read this much around it (10 fps: 3 frames)
MAX_UTTERANCE_S = 15.0  # and one never runs longer (Whisper's own segments are up to 30 s)


@dataclass(frozen=True)
class TranscribeReport:
    path: Path
    utterances: int
    empty: int  # segments the engine recognised no words in
    replaced: tuple[int, int]
    audio_s: float
    vad_s: float  # compute seconds
    asr_s: float
    speakers_s: float
    by: str
    speakers: int
    low: int  # attributions below the low-confidence mark
    agree: int | None = None  # utterances whose mouths and voice say the same (by both)

    def describe(self) -> str:
        total = self.vad_s + self.asr_s + self.speakers_s
        per_min = total / (self.audio_s / 60) if self.audio_s else 0.0
        both = (
            ""
            if self.agree is None
            else f"; mouths and voice agree on {self.agree} of {self.utterances}"
        )
        return (
            f"wrote {self.path}: {self.utterances} utterances ({self.empty} without words) "
            f"from {self.audio_s:.1f} s of audio, {self.speakers} speakers by {self.by} "
            f"({self.low} attributions of low confidence{both}), replacing {self.replaced[0]} "
            f"utterances and {self.replaced[1]} annotations; VAD {self.vad_s:.1f} s, "
            f"recognition {self.asr_s:.1f} s, speakers {self.speakers_s:.1f} s "
            f"({per_min:.1f} s a minute of audio)"
        )


@dataclass(frozen=True)
class Transcript:
    utterances: list[Utterance]
    speaker_confidence: dict[str, float]  # utterance id -> the attribution's confidence
    voices: int
    by: str  # "voice", "face" or "voice+face"
    new_speakers: list[str]  # ids of the voices that are new participants
    vad_s: float  # compute seconds
    asr_s: float
    speakers_s: float
    voice: Voices | None = None  # the diarization the speakers come from
    voice_order: list[int] | None = None  # voice k is named S{order.index(k) + 1}
    # utterance id -> {"voice": who the voice says, "face": who the mouths say (None: no
    # face seen), "used": "both" where they agree, else the one the transcript took}
    sources: dict[str, dict[str, str | None]] | None = None


def smooth(labels: list[int], words: list[Word]) -> list[int]:
    """A word whose speaker differs from both its neighbours' (the same one), with no
    pause around it, takes theirs: one word is too short to tell a voice by."""
    out = list(labels)
    for k in range(1, len(words) - 1):
        if (
            labels[k - 1] == labels[k + 1] != labels[k]
            and words[k].start_s - words[k - 1].end_s < PAUSE_S
            and words[k + 1].start_s - words[k].end_s < PAUSE_S
        ):
            out[k] = labels[k - 1]
    return out


def utterance_words(words: list[Word], labels: list[int], per_word: bool) -> list[list[int]]:
    """Indices of the words of each utterance: cut at a pause, where the speaker changes
    and at MAX_UTTERANCE_S. A segment engine's words are its segments: each one alone."""
    if not per_word:
        return [[k] for k in range(len(words))]
    groups: list[list[int]] = []
    for k, w in enumerate(words):
        g = groups[-1] if groups else None
        if (
            g is None
            or w.start_s - words[g[-1]].end_s >= PAUSE_S
            or labels[k] != labels[g[-1]]
            or w.end_s - words[g[0]].start_s > MAX_UTTERANCE_S
        ):
            groups.append([k])
        else:
            g.append(k)
    return groups


@dataclass(frozen=True)
class Heard:
    """What the VAD and the engine found, before anyone is said to have spoken it."""

    speech: list[tuple[float, float]]
    words: list[Word]
    per_word: bool
    vad_s: float  # compute seconds
    asr_s: float


def hear(audio: Audio, vad: Vad, engine: Recogniser) -> Heard:
    t = time.perf_counter()
    speech = vad.segments(audio.samples)
    vad_s = time.perf_counter() - t
    t = time.perf_counter()
    words = engine.words(audio.samples, speech)
    return Heard(speech, words, engine.per_word, vad_s, time.perf_counter() - t)


def transcribe_audio(
    audio: Audio,
    vad: Vad,
    engine: Recogniser,
    speakers: int | None = None,
    people: list[str] | None = None,
    face: Mouths | None = None,
    cfg: SpeakerConfig | None = None,
    encoder: VoiceEncoder | None = None,
    first_id: int = 1,
) -> Transcript:
    """The utterances of the speech in ``audio``, each with a speaker: a voice S1..SN, or
    one of ``people`` (the participants with face tracks) where ``face`` is given.
    ``speakers``: at most how many voices there are (None: at most 8)."""
    return attribute(
        audio, hear(audio, vad, engine), speakers, people, face, cfg, encoder, first_id
    )


def attribute(
    audio: Audio,
    heard: Heard,
    speakers: int | None = None,
    people: list[str] | None = None,
    face: Mouths | None = None,
    cfg: SpeakerConfig | None = None,
    encoder: VoiceEncoder | None = None,
    first_id: int = 1,
) -> Transcript:
    """The words heard cut into utterances, each with its speaker.

    Each word gets a posterior over the speakers (its voice frames', its mouths' over
    the word and FACE_MARGIN_S around it, or both fused); the words are cut into
    utterances where the most likely speaker changes, and an utterance's posterior is
    the mean of its words' (weighted by their durations)."""
    speech, words, vad_s, asr_s = heard.speech, heard.words, heard.vad_s, heard.asr_s
    t = time.perf_counter()
    spans = [(w.start_s, w.end_s) for w in words]
    voice = voices(audio.samples, speech, speakers, cfg, encoder, spans)
    pv = [voice.of(a, b) for a, b in spans]
    people = people or []
    seen = face is not None and any(p in face.series for p in people)
    pf = [
        face.posterior(audio.time_ns(a - FACE_MARGIN_S), audio.time_ns(b + FACE_MARGIN_S), people)
        if face is not None and seen
        else None
        for a, b in spans
    ]
    mapping = None
    if any(f is not None for f in pf):
        if voice.count > 1:
            mapping, post = fuse(pv, pf, [b - a for a, b in spans])
            by = "voice+face"
        else:
            post = [f if f is not None else np.ones(len(people)) / len(people) for f in pf]
            by = "face"
        names, new = list(people), []
    else:
        # Voices in the order they first speak: S1 is the first voice heard.
        order = list(dict.fromkeys(int(p.argmax()) for p in pv))
        order += [k for k in range(voice.count) if k not in order]
        post = [p[order] for p in pv]
        names = new = [f"S{k + 1}" for k in range(voice.count)]
        by = "voice"
    labels = smooth([int(p.argmax()) for p in post], words)
    utts, conf, sources = [], {}, {}
    for k, g in enumerate(utterance_words(words, labels, heard.per_word)):
        uid = f"u{first_id + k:04d}"
        weight = np.array([max(spans[i][1] - spans[i][0], 0.05) for i in g])
        p = np.average(np.stack([post[i] for i in g]), axis=0, weights=weight)
        who = int(
            np.bincount([labels[i] for i in g], weights=weight, minlength=len(names)).argmax()
        )
        scores = [words[i].confidence for i in g if words[i].confidence is not None]
        a, b = min(spans[i][0] for i in g), max(spans[i][1] for i in g)  # word times may
        a = max(a, 0.0)  # overlap a little, or start before the signal when padded
        utts.append(
            Utterance(
                uid,
                audio.time_ns(a),
                audio.time_ns(max(a, b)),
                names[who],
                "".join(words[i].text for i in g).strip(),
                SOURCE_ASR,
                float(np.mean(scores)) if scores else None,
            )
        )
        conf[uid] = round(float(p[who]), 3)
        if mapping is not None:
            sources[uid] = agreement(g, weight, pv, pf, mapping, names, names[who])
    used = {u.speaker for u in utts}
    return Transcript(
        utts,
        conf,
        voice.count,
        by,
        [n for n in new if n in used],
        vad_s,
        asr_s,
        time.perf_counter() - t,
        voice,
        order if by == "voice" else None,
        sources if mapping is not None else None,
    )


def agreement(
    group: list[int],
    weight: np.ndarray,
    pv: list[np.ndarray],
    pf: list[np.ndarray | None],
    mapping: np.ndarray,
    names: list[str],
    chosen: str,
) -> dict[str, str | None]:
    """Who the voice and who the mouths say spoke an utterance (its words' posteriors,
    weighted by their durations), and which the transcript used: "both" where they
    agree, else "voice" or "face" (or "fused" where the product of the two chose a
    third)."""
    v = int(np.average(np.stack([pv[i] for i in group]), axis=0, weights=weight).argmax())
    by_voice = names[mapping[v]] if mapping[v] >= 0 else None
    seen = [(pf[i], w) for i, w in zip(group, weight, strict=True) if pf[i] is not None]
    by_face = (
        names[
            int(
                np.average(
                    np.stack([f for f, _ in seen]), axis=0, weights=[w for _, w in seen]
                ).argmax()
            )
        ]
        if seen
        else None
    )
    used = (
        "both"
        if chosen == by_voice == by_face
        else "voice"
        if chosen == by_voice
        else "face"
        if chosen == by_face
        else "fused"
    )
    return {"voice": by_voice, "face": by_face, "used": used}


def participants_after(
    info: SessionInfo, heard: list[str], seen: set[str], roster: Roster | None
) -> tuple[SessionInfo, dict[str, str]]:
    """The metadata with the people the capture found: its robots, the humans whose face
    tracks it has (``seen``), and the voices ``heard`` without a face (S1..SN), each
    named by the participant list where it names them (by id or alias: ``S1``); the
    placeholders nobody saw or heard are gone. Returns (info, voice -> participant id)."""
    keep = [p for p in info.participants if p.role != ROLE_HUMAN or p.id in seen]
    taken = {p.id for p in keep}
    named = {p.id: p for p in roster.participants} if roster else {}
    ids: dict[str, str] = {}
    added: list[Participant] = []
    for name in heard:
        pid = roster.resolve(name) if roster else None
        if pid is not None and pid not in taken and named[pid].role == ROLE_HUMAN:
            added.append(named[pid])
        else:
            pid, k = name, 1
            while pid in taken:
                pid, k = f"{name}_{k}", k + 1
            added.append(Participant(pid, ROLE_HUMAN, f"Speaker {name[1:]}"))
        taken.add(pid)
        ids[name] = pid
    if len(taken) > MAX_PARTICIPANTS:
        raise InputError(
            f"{len(taken)} participants with the new voices (at most {MAX_PARTICIPANTS})",
            "--speakers",
            "give fewer --speakers",
        )
    people = (*keep, *added)
    aliases = {pid: list(v) for pid, v in stored_aliases(info).items() if pid in taken}
    if roster:
        for pid, v in roster.aliases.items():
            if pid in ids.values() and v:
                aliases[pid] = list(v)
    extra = with_aliases(info.extra, Roster(list(people), aliases))
    return replace(info, participants=people, extra=extra), ids


def seen_participants(log: SessionLog) -> set[str]:
    """The participants some face track of the log is assigned to."""
    if not log.face_cameras:
        return set()
    return {b.participant for _, _, boxes in log.faces() for b in boxes if b.participant}


def transcribe_log(
    path: Path,
    out: Path,
    engine_spec: str = DEFAULT_ENGINE,
    language: str | None = "en",
    vad_config: VadConfig | None = None,
    in_place: bool = False,
    speakers: int | None = None,
    speaker_config: SpeakerConfig | None = None,
    participants: Path | None = None,
) -> TranscribeReport:
    log = SessionLog(path)
    roster = None
    if participants is not None:
        problems = Problems()
        roster = load_participants(participants, problems)
        if problems:
            raise InputProblems(problems)
    audio = read_audio(log)
    engine = load_engine(engine_spec, language)
    vad = Vad(vad_config)
    seen = seen_participants(log)
    tracked = [p.id for p in log.info.humans if p.id in seen]
    face = mouths(log) if tracked else None
    cfg = speaker_config or SpeakerConfig()
    tr = transcribe_audio(audio, vad, engine, speakers, tracked, face, cfg)
    what = {
        "engine": engine.name,
        "language": language,
        "vad": "silero-vad",
        "vad_config": asdict(vad.config),
        "segments": len(tr.utterances),
    }
    info = relabelled_info(log, session_zero(log), None, what, "transcribed")
    info, ids = participants_after(info, tr.new_speakers, seen, roster)
    utts = [replace(u, speaker=ids.get(u.speaker, u.speaker)) for u in tr.utterances]
    info.extra["transcribed"]["speakers"] = {
        "by": tr.by,
        "encoder": "resemblyzer",
        "given": speakers,
        "voices": tr.voices,
        "new_participants": list(ids.values()),
        "voice_names": ids,
        "low_confidence": cfg.low_confidence,
        "confidence": tr.speaker_confidence,
        **({"sources": tr.sources} if tr.sources is not None else {}),
    }
    before = (len(log.utterances), len(log.annotations))
    write_labels(log, out, utts, {}, info, [*([participants] if participants else [])], in_place)
    low = sum(c < cfg.low_confidence for c in tr.speaker_confidence.values())
    return TranscribeReport(
        out,
        len(utts),
        sum(1 for u in utts if not u.text),
        before,
        audio.duration_s,
        tr.vad_s,
        tr.asr_s,
        tr.speakers_s,
        tr.by,
        len({u.speaker for u in utts}),
        low,
        None if tr.sources is None else sum(v["used"] == "both" for v in tr.sources.values()),
    )


@click.command("transcribe", help=__doc__)
@click.argument("session", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--engine",
    default=DEFAULT_ENGINE,
    show_default=True,
    metavar="ENGINE",
    help=f"Speech recogniser: {', '.join(ENGINES)}.",
)
@click.option(
    "--language",
    default="en",
    show_default=True,
    help="Language of the speech (Whisper's codes; pocketsphinx: en only).",
)
@click.option(
    "--vad-threshold",
    type=float,
    default=VadConfig.threshold,
    show_default=True,
    help="Speech probability above which audio is speech.",
)
@click.option(
    "--max-speech",
    type=float,
    default=VadConfig.max_speech_s,
    show_default=True,
    help="Seconds; longer speech is cut at its longest pause.",
)
@click.option(
    "--speakers",
    type=click.IntRange(1, 16),
    metavar="N",
    help="At most how many people speak: fewer voices where the audio does not "
    "earn more [default: at most 8].",
)
@click.option(
    "--participants",
    "-p",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Participant list (CSV or JSON) naming the voices: a row whose id or "
    "alias is S1 is the first voice heard.",
)
@click.option(
    "--low-confidence",
    type=click.FloatRange(0, 1),
    show_default=True,
    default=SpeakerConfig.low_confidence,
    help="Attributions below this are flagged in the replay.",
)
@click.option("--out", "-o", type=click.Path(path_type=Path), help="The new log.")
@click.option("--in-place", is_flag=True, help="Replace SESSION itself (atomically).")
def transcribe_command(
    session: Path,
    engine: str,
    language: str,
    vad_threshold: float,
    max_speech: float,
    speakers: int | None,
    participants: Path | None,
    low_confidence: float,
    out: Path | None,
    in_place: bool,
) -> int:
    target = resolve_output(session, out, in_place, [participants] if participants else [])
    config = VadConfig(threshold=vad_threshold, max_speech_s=max_speech)
    report = transcribe_log(
        session,
        target,
        engine,
        language,
        config,
        in_place,
        speakers,
        SpeakerConfig(low_confidence=low_confidence),
        participants,
    )
    click.echo(report.describe())
    return 0
