"""The speech in a log's audio, as its transcript.

\b
Examples:
  mhri-replay record transcribe capture.mcap -o transcribed.mcap
  mhri-replay record transcribe capture.mcap --in-place
  mhri-replay record transcribe capture.mcap --engine whisper:~/models/whisper-small \\
      -o transcribed.mcap

\b
Voice activity detection (Silero VAD) finds the speech in /audio/mic; each segment
is recognised offline by the engine, pocketsphinx (the default: its English model
ships in its wheel) or a Whisper model in a local folder (whisper:FOLDER, extra hf).
Every segment becomes an utterance with source "asr", its times, the engine's
confidence and no speaker (the model's scene recognition predicts who spoke); what the
engine returns is kept as it is, empty text included. The log's transcript and its
annotations (which belong to the old utterances) are replaced; everything else is
copied byte for byte. `record export --to eaf` then gives the file to correct in
ELAN, and `record annotate` brings the corrections back.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import click

from mhri_replay.core.constants import SOURCE_ASR
from mhri_replay.engine.asr import DEFAULT_ENGINE, ENGINES, Recogniser, load_engine
from mhri_replay.inputs.audio import Audio, read_audio
from mhri_replay.inputs.vad import Vad, VadConfig
from mhri_replay.logs.format import Utterance
from mhri_replay.logs.reader import SessionLog
from mhri_replay.recorders.annotate import relabelled_info, resolve_output, write_labels
from mhri_replay.recorders.labelling import session_zero


@dataclass(frozen=True)
class TranscribeReport:
    path: Path
    utterances: int
    empty: int  # segments the engine recognised no words in
    replaced: tuple[int, int]
    audio_s: float
    vad_s: float  # compute seconds
    asr_s: float

    def describe(self) -> str:
        per_min = (self.vad_s + self.asr_s) / (self.audio_s / 60) if self.audio_s else 0.0
        return (f"wrote {self.path}: {self.utterances} utterances ({self.empty} without words) "
                f"from {self.audio_s:.1f} s of audio, replacing {self.replaced[0]} utterances "
                f"and {self.replaced[1]} annotations; VAD {self.vad_s:.1f} s, recognition "
                f"{self.asr_s:.1f} s ({per_min:.1f} s a minute of audio)")


def transcribe_audio(audio: Audio, vad: Vad, engine: Recogniser,
                     first_id: int = 1) -> tuple[list[Utterance], float, float]:
    """Utterances of the speech in ``audio``, and the VAD's and the engine's seconds."""
    t = time.perf_counter()
    segments = vad.segments(audio.samples)
    vad_s = time.perf_counter() - t
    utts = []
    t = time.perf_counter()
    for k, (a, b) in enumerate(segments):
        got = engine.recognise(audio.samples[round(a * audio.sample_rate):
                                             round(b * audio.sample_rate)])
        utts.append(Utterance(f"u{first_id + k:04d}", audio.time_ns(a), audio.time_ns(b), None,
                              got.text, SOURCE_ASR, got.confidence))
    return utts, vad_s, time.perf_counter() - t


def transcribe_log(path: Path, out: Path, engine_spec: str = DEFAULT_ENGINE,
                   language: str | None = "en", vad_config: VadConfig | None = None,
                   in_place: bool = False) -> TranscribeReport:
    log = SessionLog(path)
    audio = read_audio(log)
    engine = load_engine(engine_spec, language)
    vad = Vad(vad_config)
    utts, vad_s, asr_s = transcribe_audio(audio, vad, engine)
    what = {"engine": engine.name, "language": language, "vad": "silero-vad",
            "vad_config": asdict(vad.config), "segments": len(utts)}
    info = relabelled_info(log, session_zero(log), None, what, "transcribed")
    before = (len(log.utterances), len(log.annotations))
    write_labels(log, out, utts, {}, info, [], in_place)
    return TranscribeReport(out, len(utts), sum(1 for u in utts if not u.text), before,
                            audio.duration_s, vad_s, asr_s)


@click.command("transcribe", help=__doc__)
@click.argument("session", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--engine", default=DEFAULT_ENGINE, show_default=True, metavar="ENGINE",
              help=f"Speech recogniser: {', '.join(ENGINES)}.")
@click.option("--language", default="en", show_default=True,
              help="Language of the speech (Whisper's codes; pocketsphinx: en only).")
@click.option("--vad-threshold", type=float, default=VadConfig.threshold, show_default=True,
              help="Speech probability above which audio is speech.")
@click.option("--max-speech", type=float, default=VadConfig.max_speech_s, show_default=True,
              help="Seconds; longer speech is cut at its longest pause.")
@click.option("--out", "-o", type=click.Path(path_type=Path),
              help="The new log.")
@click.option("--in-place", is_flag=True, help="Replace SESSION itself (atomically).")
def transcribe_command(session: Path, engine: str, language: str, vad_threshold: float,
                       max_speech: float, out: Path | None, in_place: bool) -> int:
    target = resolve_output(session, out, in_place)
    config = VadConfig(threshold=vad_threshold, max_speech_s=max_speech)
    report = transcribe_log(session, target, engine, language, config, in_place)
    click.echo(report.describe())
    return 0
