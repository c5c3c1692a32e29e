"""Speech in the real pyannote sample: voice activity against its RTTM, word error rate
against its STM, and seconds of compute per minute of audio.

\b
    python bench/bench_asr.py
    python bench/bench_asr.py --whisper ~/models/whisper-base     # a local Whisper too
    python bench/bench_asr.py --wav x.wav --rttm x.rttm --stm x.stm

Runs the code of `record transcribe` (``transcribe_audio``: Silero VAD, then the engine
on each speech segment) on the 30 s two-speaker sample of tests/data/real/.

- VAD: frame-level (10 ms) precision, recall and F1 of the speech segments against
  the union of the RTTM's speaker turns.
- WER: jiwer's word error rate of the whole hypothesis (segments in time order)
  against the STM's words in time order, both lower-cased with punctuation removed.
  Baseline in the same run: the same engine on the RTTM's own turns (an oracle
  segmentation), which tells what the VAD's segmentation costs.
- Speed: wall-clock and CPU seconds a minute of audio, for the VAD and the engine;
  real time is 60 s a minute. The engine's model loading is timed on its own.
"""

from __future__ import annotations

import os
import re
import time
import wave
from pathlib import Path

import click
import numpy as np

from mhri_replay.engine.asr import load_engine
from mhri_replay.inputs.audio import SPEECH_RATE, Audio, resample
from mhri_replay.inputs.vad import Vad
from mhri_replay.recorders.transcribe import transcribe_audio

REAL = Path(__file__).resolve().parents[1] / "tests" / "data" / "real"
FRAME_S = 0.01


def read_wav(path: Path) -> Audio:
    with wave.open(str(path)) as w:
        if w.getsampwidth() != 2:
            raise click.UsageError(f"{path}: 16-bit PCM WAV only")
        pcm = np.frombuffer(w.readframes(w.getnframes()), "<i2").reshape(-1, w.getnchannels())
        rate = w.getframerate()
    return Audio(resample(pcm.mean(axis=1).astype(np.float32) / 32768, rate, SPEECH_RATE),
                 SPEECH_RATE, 0)


def rttm_turns(path: Path) -> list[tuple[float, float]]:
    out = []
    for line in path.read_text().splitlines():
        f = line.split()
        if f and f[0] == "SPEAKER":
            out.append((float(f[3]), float(f[3]) + float(f[4])))
    return out


def stm_words(path: Path) -> str:
    rows = [line.split(maxsplit=5) for line in path.read_text().splitlines()
            if line.strip() and not line.startswith(";;")]
    return " ".join(r[5] for r in sorted(rows, key=lambda r: float(r[3])) if len(r) > 5)


def normalise(text: str) -> str:
    """Lower case, no punctuation but the apostrophes of words ("didn't")."""
    return " ".join(re.sub(r"[^a-z0-9' ]+", " ", text.lower()).replace(" '", " ").split())


def frames(spans: list[tuple[float, float]], seconds: float) -> np.ndarray:
    mask = np.zeros(int(np.ceil(seconds / FRAME_S)), bool)  # (frames,)
    for a, b in spans:
        mask[int(round(a / FRAME_S)):int(round(b / FRAME_S))] = True
    return mask


def agreement(hyp: np.ndarray, ref: np.ndarray) -> tuple[float, float, float]:
    tp = float((hyp & ref).sum())
    p = tp / max(hyp.sum(), 1)
    r = tp / max(ref.sum(), 1)
    return p, r, 2 * p * r / max(p + r, 1e-12)


def wer(reference: str, hypothesis: str) -> float:
    try:
        import jiwer
    except ImportError:
        raise click.UsageError('the WER needs jiwer: pip install -e ".[dev]"') from None
    return jiwer.wer(normalise(reference), normalise(hypothesis))


def measure(engine_spec: str, audio: Audio, reference: str, turns: list[tuple[float, float]],
            vad_cpu_s: float) -> None:
    t = time.perf_counter()
    engine = load_engine(engine_spec)
    load_s = time.perf_counter() - t
    vad = Vad()
    c0, w0 = time.process_time(), time.perf_counter()
    utts, vad_s, asr_s = transcribe_audio(audio, vad, engine)
    cpu_s, wall_s = time.process_time() - c0, time.perf_counter() - w0
    hyp = " ".join(u.text for u in utts)
    oracle = " ".join(engine.recognise(audio.samples[round(a * SPEECH_RATE):round(b * SPEECH_RATE)]
                                       ).text for a, b in sorted(turns))
    minutes = audio.duration_s / 60
    confs = [u.confidence for u in utts if u.confidence is not None]
    print(f"\n{engine.name} (model loaded in {load_s:.1f} s)")
    print(f"  WER, VAD segments:      {wer(reference, hyp):.3f}  ({len(utts)} segments, "
          f"mean confidence {np.mean(confs) if confs else float('nan'):.2f})")
    print(f"  WER, the RTTM's turns:  {wer(reference, oracle):.3f}  (baseline: oracle "
          "segmentation)")
    print(f"  compute a minute of audio: VAD {vad_s / minutes:.1f} s, recognition "
          f"{asr_s / minutes:.1f} s wall; CPU: {cpu_s / minutes:.1f} s in all, of which "
          f"about {vad_cpu_s / minutes:.1f} s VAD ({wall_s / minutes / 60:.2f}x real time, "
          "wall)")
    print(f"  hypothesis: {normalise(hyp)}")


@click.command()
@click.option("--wav", type=click.Path(exists=True, path_type=Path),
              default=REAL / "pyannote_sample.wav", show_default=True)
@click.option("--rttm", type=click.Path(exists=True, path_type=Path),
              default=REAL / "pyannote_sample.rttm", show_default=True)
@click.option("--stm", type=click.Path(exists=True, path_type=Path),
              default=REAL / "pyannote_sample.stm", show_default=True)
@click.option("--whisper", "whisper", type=click.Path(exists=True, file_okay=False),
              help="Also measure a local Whisper folder (extra hf).")
def main(wav: Path, rttm: Path, stm: Path, whisper: str | None) -> None:
    audio = read_wav(wav)
    turns = rttm_turns(rttm)
    print(f"{wav.name}: {audio.duration_s:.1f} s; load average {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} CPUs (a shared machine: timings are upper bounds)")
    vad = Vad()
    t, c = time.perf_counter(), time.process_time()
    segs = vad.segments(audio.samples)
    vad_s, vad_cpu_s = time.perf_counter() - t, time.process_time() - c
    p, r, f1 = agreement(frames(segs, audio.duration_s), frames(turns, audio.duration_s))
    print(f"VAD against the RTTM ({len(segs)} segments, {len(turns)} turns): precision "
          f"{p:.3f}, recall {r:.3f}, F1 {f1:.3f} at {FRAME_S * 1000:.0f} ms frames; "
          f"{vad_s / (audio.duration_s / 60):.2f} s wall, {vad_cpu_s / (audio.duration_s / 60):.2f} "
          "s CPU a minute of audio")
    reference = stm_words(stm)
    measure("pocketsphinx", audio, reference, turns, vad_cpu_s)
    if whisper:
        measure(f"whisper:{whisper}", audio, reference, turns, vad_cpu_s)


if __name__ == "__main__":
    main()
