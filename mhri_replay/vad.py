"""Voice activity: where a recording holds speech.

Silero VAD (silero-vad; its TorchScript model ships inside the wheel, nothing is
downloaded) scores every 32 ms window of 16 kHz audio and joins the windows above a
threshold into speech segments. The defaults are Silero's own, except that a stretch
of speech longer than ``max_speech_s`` is cut at its longest pause, so that one
segment rarely holds several people's turns.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .audio import SPEECH_RATE
from .errors import InputError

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
            raise InputError(f"VAD threshold {self.threshold} is not in (0, 1)",
                             "--vad-threshold", "e.g. 0.5")
        for name in ("min_speech_s", "min_silence_s", "speech_pad_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or not 0 <= value <= 10:
                raise InputError(f"VAD {name} {value} s is out of range", f"--{name}",
                                 "give 0 to 10 seconds")
        if not math.isfinite(self.max_speech_s) or not 1 <= self.max_speech_s <= 600:
            raise InputError(f"VAD max_speech_s {self.max_speech_s} s is out of range",
                             "--max-speech", "give 1 to 600 seconds")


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
        spans = get_speech_timestamps(
            torch.from_numpy(np.ascontiguousarray(samples, np.float32)), self._model,
            threshold=c.threshold, sampling_rate=SPEECH_RATE,
            min_speech_duration_ms=round(c.min_speech_s * 1000),
            max_speech_duration_s=c.max_speech_s,
            min_silence_duration_ms=round(c.min_silence_s * 1000),
            speech_pad_ms=round(c.speech_pad_s * 1000))
        # In samples: exact, where return_seconds would round to 0.1 s.
        return [(s["start"] / SPEECH_RATE, s["end"] / SPEECH_RATE) for s in spans]
