"""Voice activity: where a recording holds speech.

Silero VAD (silero-vad; its TorchScript model ships inside the wheel, nothing is
downloaded) scores every 32 ms window of 16 kHz audio and joins the windows above a
threshold into speech segments. The defaults are Silero's own, except that a stretch
of speech longer than ``max_speech_s`` is cut at its longest pause, so that one
segment rarely holds several people's turns.

``speech_activity`` gives a log's speech segments on the log's clock: the replay
draws them as a timeline, and a model trained with audio cues reads, for each
utterance's window, the share of it that is speech and whether its last 0.5 s is,
beside a flag that says whether the log has a microphone at all.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from mhri_replay.core.constants import TOPIC_AUDIO
from mhri_replay.core.errors import InputError
from mhri_replay.core.threads import compute_threads
from mhri_replay.inputs.microphone import SPEECH_RATE, read_audio
from mhri_replay.logs.reader import SessionLog

HINT = "pip install silero-vad (it comes with mhri-replay: pip install -e .)"


@dataclass(frozen=True)
class VadConfig:
    threshold: float = 0.5
    """Speech probability above which a window is speech (Silero's default)."""
    min_speech_s: float = 0.25
    """Shorter bursts are dropped (Silero's default: coughs and clicks)."""
    min_silence_s: float = 0.1
    """A pause this long ends a segment (Silero's default)."""
    speech_pad_s: float = 0.03
    """Added at both ends of a segment (Silero's default)."""
    max_speech_s: float = 10.0
    """Longer stretches are cut at their longest pause (a turn of the paper's corpus is
    4.4 s on average; 10 s keeps long turns whole)."""

    def __post_init__(self) -> None:
        if not 0 < self.threshold < 1:
            raise InputError(
                f"VAD threshold {self.threshold} is not in (0, 1)", "--vad-threshold", "e.g. 0.5"
            )
        for name in ("min_speech_s", "min_silence_s", "speech_pad_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or not 0 <= value <= 10:
                raise InputError(
                    f"VAD {name} {value} s is out of range", f"--{name}", "give 0 to 10 seconds"
                )
        if not math.isfinite(self.max_speech_s) or not 1 <= self.max_speech_s <= 600:
            raise InputError(
                f"VAD max_speech_s {self.max_speech_s} s is out of range",
                "--max-speech",
                "give 1 to 600 seconds",
            )


class Vad:
    """Silero VAD, loaded once: ``Vad().segments(samples)``."""

    def __init__(self, config: VadConfig | None = None):
        try:
            from silero_vad import load_silero_vad
        except ImportError:
            raise InputError("voice activity detection needs silero-vad", None, HINT) from None
        self.config = config or VadConfig()
        with warnings.catch_warnings():  # its loader uses APIs that torch and Python deprecate
            warnings.simplefilter("ignore", DeprecationWarning)
            self._model = load_silero_vad()  # TorchScript, from the package's own data folder

    def segments(self, samples: np.ndarray) -> list[tuple[float, float]]:
        """(start, end) seconds of speech in (N,) float32 audio at 16 kHz, in order."""
        import torch
        from silero_vad import get_speech_timestamps

        c = self.config
        # One intra-op thread: the model steps through 32 ms windows one by one, and a
        # second thread only synchronises (30 s of audio: 1.3 s on one, 52 s on two
        # threads of a loaded 2-core machine, load 15).
        with compute_threads(1):
            spans = get_speech_timestamps(
                torch.from_numpy(np.ascontiguousarray(samples, np.float32)),
                self._model,
                threshold=c.threshold,
                sampling_rate=SPEECH_RATE,
                min_speech_duration_ms=round(c.min_speech_s * 1000),
                max_speech_duration_s=c.max_speech_s,
                min_silence_duration_ms=round(c.min_silence_s * 1000),
                speech_pad_ms=round(c.speech_pad_s * 1000),
            )
        # In samples: exact, where return_seconds would round to 0.1 s.
        return [(s["start"] / SPEECH_RATE, s["end"] / SPEECH_RATE) for s in spans]


# -- a log's speech, as the model and the replay see it --------------------------------------

AUDIO_CUES = ("has a microphone", "speech fraction", "speech in the last 0.5 s")
N_AUDIO = len(AUDIO_CUES)
END_S = 0.5  # the end of an utterance: did its speaker still speak, or was the floor free?


@dataclass(frozen=True)
class SpeechActivity:
    """Where a log's microphone holds speech, on the log's clock."""

    segments_ns: np.ndarray  # (N, 2) int64 log times of the speech segments, in order
    start_ns: int  # the span the microphone covers
    end_ns: int

    def fraction(self, t0_ns: int, t1_ns: int) -> float:
        """Share of [t0, t1] that is speech; for an empty span, whether t0 is in speech."""
        if t1_ns <= t0_ns:
            s = self.segments_ns
            return float(bool(((s[:, 0] <= t0_ns) & (t0_ns < s[:, 1])).any()))
        lo = np.maximum(self.segments_ns[:, 0], t0_ns)
        hi = np.minimum(self.segments_ns[:, 1], t1_ns)
        return float(np.clip(hi - lo, 0, None).sum() / (t1_ns - t0_ns))

    def cues(self, t0_ns: int, t1_ns: int) -> np.ndarray:
        """(N_AUDIO,) float32 in AUDIO_CUES order for an utterance's window [t0, t1]; all 0
        (no microphone) where the recording does not reach the window."""
        if t1_ns < self.start_ns or t0_ns > self.end_ns:
            return np.zeros(N_AUDIO, np.float32)
        last = max(t0_ns, t1_ns - round(END_S * 1e9))
        return np.array([1.0, self.fraction(t0_ns, t1_ns), self.fraction(last, t1_ns)], np.float32)


def no_microphone() -> np.ndarray:
    """The audio cues of an utterance without a microphone: the model is told so."""
    return np.zeros(N_AUDIO, np.float32)


def speech_activity(log: SessionLog, vad: Vad | None = None) -> SpeechActivity | None:
    """The speech on the log's microphone (None: the log has none); LogError when the
    audio cannot be read."""
    if TOPIC_AUDIO not in log.topics or log.topics[TOPIC_AUDIO].count == 0:
        return None
    audio = read_audio(log)
    spans = (vad or Vad()).segments(audio.samples)
    segments = np.array([(audio.time_ns(a), audio.time_ns(b)) for a, b in spans], np.int64).reshape(
        -1, 2
    )
    return SpeechActivity(segments, audio.start_ns, audio.time_ns(audio.duration_s))
