"""Offline speech recognition of speech segments: text and a confidence for each.

Two engines, neither of which downloads anything:
- ``pocketsphinx`` (the default): CMU PocketSphinx 5 with the US English acoustic
  model, language model and dictionary that ship inside its wheel. The confidence is
  the mean posterior probability of the recognised words (fillers and silences left
  out), from the decoder's best path.
- ``whisper:FOLDER``: a Whisper model saved with ``save_pretrained`` (model, feature
  extractor and tokenizer) in a local folder, run through transformers (the ``hf``
  extra). The confidence is exp(mean log probability of the generated tokens), as
  Whisper's own ``avg_logprob``, so that it reads like an imported Whisper transcript's.

A wrong transcript is still data: whatever the engine returns, empty text included,
is kept with its confidence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from typing import Protocol

import numpy as np

from mhri_replay.core.errors import InputError
from mhri_replay.inputs.audio import SPEECH_RATE

DEFAULT_ENGINE = "pocketsphinx"
ENGINES = ("pocketsphinx", "whisper:FOLDER")


@dataclass(frozen=True)
class Recognised:
    text: str
    confidence: float | None  # 0-1; None when the engine gives no score (no words)


class Recogniser(Protocol):
    name: str  # as stored in the log's metadata

    def recognise(self, samples: np.ndarray) -> Recognised:
        """(N,) float32 audio at 16 kHz -> text and confidence."""
        ...


class PocketSphinx:
    name = "pocketsphinx"

    def __init__(self) -> None:
        try:
            import pocketsphinx
        except ImportError:
            raise InputError("the pocketsphinx engine needs pocketsphinx", "--engine",
                             "pip install pocketsphinx (it comes with mhri-replay)") from None
        # bestpath: word posteriors for the confidence; the model files are the wheel's own.
        self._decoder = pocketsphinx.Decoder(samprate=SPEECH_RATE, bestpath=True,
                                             loglevel="FATAL")
        self.name = f"pocketsphinx {version('pocketsphinx')} (en-us)"

    def recognise(self, samples: np.ndarray) -> Recognised:
        pcm = (np.clip(samples, -1, 1) * 32767).astype("<i2")  # (N,) the decoder's input
        d = self._decoder
        d.start_utt()
        d.process_raw(pcm.tobytes(), full_utt=True)
        d.end_utt()
        hyp = d.hyp()
        words = [s.prob for s in d.seg() if not s.word.startswith(("<", "["))]
        return Recognised(hyp.hypstr.strip() if hyp else "",
                          float(np.clip(np.mean(words), 0, 1)) if words else None)


class Whisper:
    """A local Whisper folder; ``language`` as Whisper names it (``en``, ``fr``...)."""

    def __init__(self, folder: Path, language: str | None = "en"):
        if not (folder / "config.json").is_file():
            raise InputError("not a saved Hugging Face model (no config.json)", str(folder),
                             "give a folder written by save_pretrained (model, feature "
                             "extractor and tokenizer)")
        try:
            from transformers import WhisperForConditionalGeneration, WhisperProcessor
        except ImportError:
            raise InputError("the whisper engine needs transformers", "--engine",
                             'pip install -e ".[hf]"') from None
        try:
            self._processor = WhisperProcessor.from_pretrained(folder, local_files_only=True)
            self._model = WhisperForConditionalGeneration.from_pretrained(
                folder, local_files_only=True).eval()
        except (OSError, ValueError) as e:
            raise InputError(f"cannot load a Whisper model from it ({e})", str(folder),
                             "give a folder with a Whisper model, its feature extractor "
                             "and tokenizer (save_pretrained)") from None
        self._language = language
        self.name = f"whisper {folder.name}"

    def recognise(self, samples: np.ndarray) -> Recognised:
        import torch

        feats = self._processor(samples, sampling_rate=SPEECH_RATE,
                                return_tensors="pt").input_features  # (1, mels, frames)
        with torch.inference_mode():
            out = self._model.generate(feats, language=self._language, task="transcribe",
                                       return_dict_in_generate=True, output_scores=True)
            logp = self._model.compute_transition_scores(out.sequences, out.scores,
                                                         normalize_logits=True)  # (1, T)
        text = self._processor.batch_decode(out.sequences, skip_special_tokens=True)[0]
        scores = logp[0][torch.isfinite(logp[0])]
        conf = math.exp(float(scores.mean())) if len(scores) else None
        return Recognised(text.strip(), conf)


def load_engine(spec: str, language: str | None = "en") -> Recogniser:
    """``pocketsphinx`` or ``whisper:FOLDER``."""
    if spec == "pocketsphinx":
        if language not in (None, "en"):
            raise InputError(f"pocketsphinx ships an English model only, not '{language}'",
                             "--language", "use --engine whisper:FOLDER for other languages")
        return PocketSphinx()
    kind, sep, folder = spec.partition(":")
    if kind == "whisper" and sep and folder:
        return Whisper(Path(folder).expanduser(), language)
    raise InputError(f"unknown engine '{spec}'", "--engine",
                     f"engines: {', '.join(ENGINES)}")
