"""Speech and speakers on real meetings: voice activity against the RTTM, word error rate
against the STM, who spoke against the RTTM, and the speed on two cores.

\b
    python bench/bench_asr.py                                  # both real recordings
    python bench/bench_asr.py --engine whisper-small --engine pocketsphinx
    python bench/bench_asr.py --wav x.wav --rttm x.rttm [--stm x.stm] [--offset S] \\
        [--speakers N]

Runs the code of `record transcribe` (``transcribe_audio``: Silero VAD, the engine,
Resemblyzer's voices) on the 30 s two-speaker pyannote sample and the 19.5 s clip of
the four-person AMI meeting IB4002 (tests/data/real/), each as its own meeting.

- VAD: frame-level (10 ms) F1 of the speech segments against the RTTM's turns.
- WER: jiwer's word error rate of all the words in time order against the STM's,
  lower-cased without punctuation. Baseline in the same run: pocketsphinx.
- Attribution: the share of transcribed speech time (10 ms frames inside an utterance
  and inside a reference turn) whose speaker is right under the best one-to-one mapping
  of the utterances' speakers to the RTTM's (Hungarian on the overlap; a frame where
  two people speak is right for either). Also: how much of the reference speech the
  utterances cover. Baseline: every utterance given the most talkative voice.
- Speed: wall-clock seconds of the VAD, the engine and the voices, against the audio's
  duration (real time: 1x); the process is pinned to two cores, the engine and torch
  to two threads.
- The AMI clip's offset in the whole meeting's RTTM is not documented: it is found by
  matching the VAD's speech to the RTTM's at every 10 ms from 1000 to 1060 s.
"""

from __future__ import annotations

import os
import re
import time
import wave
from pathlib import Path

import click
import numpy as np

from mhri_replay.inputs.audio import SPEECH_RATE, Audio, resample
from mhri_replay.inputs.vad import Vad
from mhri_replay.recorders.asr import FasterWhisper, load_engine, packaged_whisper
from mhri_replay.recorders.transcribe import transcribe_audio

REAL = Path(__file__).resolve().parents[1] / "tests" / "data" / "real"
FRAME_S = 0.01
THREADS = 2


def read_wav(path: Path) -> Audio:
    with wave.open(str(path)) as w:
        if w.getsampwidth() != 2:
            raise click.UsageError(f"{path}: 16-bit PCM WAV only")
        pcm = np.frombuffer(w.readframes(w.getnframes()), "<i2").reshape(-1, w.getnchannels())
        rate = w.getframerate()
    return Audio(resample(pcm.mean(axis=1).astype(np.float32) / 32768, rate, SPEECH_RATE),
                 SPEECH_RATE, 0)


def rttm_turns(path: Path, offset: float = 0.0, duration: float | None = None
               ) -> list[tuple[float, float, str]]:
    """(start, end, speaker) of the turns, shifted by -offset and cut to [0, duration]."""
    out = []
    for line in path.read_text().splitlines():
        f = line.split()
        if f and f[0] == "SPEAKER":
            a = float(f[3]) - offset
            b = a + float(f[4])
            if duration is None or (b > 0 and a < duration):
                out.append((max(a, 0.0), b if duration is None else min(b, duration), f[7]))
    return out


def stm_words(path: Path) -> str:
    rows = [line.split(maxsplit=5) for line in path.read_text().splitlines()
            if line.strip() and not line.startswith(";;")]
    return " ".join(r[5] for r in sorted(rows, key=lambda r: float(r[3])) if len(r) > 5)


def normalise(text: str) -> str:
    """Lower case, no punctuation but the apostrophes of words ("didn't")."""
    return " ".join(re.sub(r"[^a-z0-9' ]+", " ", text.lower()).replace(" '", " ").split())


def frames(spans, seconds: float) -> np.ndarray:
    mask = np.zeros(int(np.ceil(seconds / FRAME_S)), bool)  # (frames,)
    for a, b, *_ in spans:
        mask[max(0, int(round(a / FRAME_S))):max(0, int(round(b / FRAME_S)))] = True
    return mask


def f1(hyp: np.ndarray, ref: np.ndarray) -> float:
    tp = float((hyp & ref).sum())
    return 2 * tp / max(float(hyp.sum() + ref.sum()), 1.0)


def wer(reference: str, hypothesis: str) -> float:
    try:
        import jiwer
    except ImportError:
        raise click.UsageError('the WER needs jiwer: pip install -e ".[dev]"') from None
    return jiwer.wer(normalise(reference), normalise(hypothesis))


def attribution(utts: list[tuple[float, float, str]], turns: list[tuple[float, float, str]],
                seconds: float) -> tuple[float, float]:
    """(share of transcribed speech time with the right speaker, share of the reference
    speech inside an utterance)."""
    from scipy.optimize import linear_sum_assignment

    n = int(np.ceil(seconds / FRAME_S))
    ref_ids = sorted({s for *_, s in turns})
    hyp_ids = sorted({s for *_, s in utts})
    ref = np.stack([frames([t for t in turns if t[2] == s], seconds)[:n] for s in ref_ids], 1)
    hyp = np.stack([frames([u for u in utts if u[2] == s], seconds)[:n] for s in hyp_ids], 1)
    spoken = ref.any(1) & hyp.any(1)  # (frames,) transcribed speech
    overlap = (hyp[spoken].T.astype(float) @ ref[spoken].astype(float))  # (H, R)
    rows, cols = linear_sum_assignment(-overlap)
    right = np.zeros(n, bool)
    for h, r in zip(rows, cols, strict=True):
        right |= hyp[:, h] & ref[:, r]
    return float(right[spoken].sum() / max(spoken.sum(), 1)), \
        float(spoken.sum() / max(ref.any(1).sum(), 1))


def find_offset(audio: Audio, rttm: Path, lo: float, hi: float) -> tuple[float, float]:
    """The offset in the RTTM where the VAD's speech matches the turns best, and its F1."""
    speech = frames(Vad().segments(audio.samples), audio.duration_s)
    turns = rttm_turns(rttm)
    whole = frames(turns, max(b for _, b, _ in turns) + audio.duration_s)
    best = max((f1(speech, whole[k:k + len(speech)]), k)
               for k in range(int(lo / FRAME_S), int(hi / FRAME_S)))
    return best[1] * FRAME_S, best[0]


def engine_of(spec: str):
    if spec.startswith("whisper-"):
        return FasterWhisper(packaged_whisper(spec), "en", spec, threads=THREADS)
    return load_engine(spec)


def measure(spec: str, name: str, audio: Audio, turns, reference: str | None,
            speakers: int) -> None:
    t = time.perf_counter()
    engine = engine_of(spec)
    load_s = time.perf_counter() - t
    tr = transcribe_audio(audio, Vad(), engine, speakers)
    utts = [((u.start_ns - audio.start_ns) / 1e9, (u.end_ns - audio.start_ns) / 1e9, u.speaker)
            for u in tr.utterances]
    right, covered = attribution(utts, turns, audio.duration_s)
    total = tr.vad_s + tr.asr_s + tr.speakers_s
    # Baseline: every utterance by the voice that speaks longest.
    talk = max({s for *_, s in utts}, key=lambda s: sum(b - a for a, b, x in utts if x == s))
    one, _ = attribution([(a, b, talk) for a, b, _ in utts], turns, audio.duration_s)
    low = sum(c < 0.6 for c in tr.speaker_confidence.values())
    print(f"  {engine.name} on {name} (loaded in {load_s:.1f} s)")
    if reference is not None:
        hyp = " ".join(u.text for u in tr.utterances)
        print(f"    WER {wer(reference, hyp):.3f}  ({len(utts)} utterances)")
        print(f"    hypothesis: {normalise(hyp)}")
    print(f"    speaker right for {right:.1%} of the transcribed speech ({tr.voices} voices "
          f"of at most {speakers}; one voice for all: {one:.1%}); the utterances cover "
          f"{covered:.1%} of the reference speech; {low} of {len(utts)} attributions "
          "below 0.6")
    print(f"    compute: VAD {tr.vad_s:.2f} s, recognition {tr.asr_s:.2f} s, voices "
          f"{tr.speakers_s:.2f} s for {audio.duration_s:.1f} s of audio: "
          f"{audio.duration_s / total:.2f}x real time")


@click.command()
@click.option("--wav", type=click.Path(exists=True, path_type=Path))
@click.option("--rttm", type=click.Path(exists=True, path_type=Path))
@click.option("--stm", type=click.Path(exists=True, path_type=Path))
@click.option("--offset", type=float, default=0.0, help="Seconds of the WAV's start in the RTTM.")
@click.option("--speakers", type=int, default=2, show_default=True)
@click.option("--engine", "engines", multiple=True,
              help="Engines to measure [default: whisper-base and pocketsphinx].")
def main(wav: Path | None, rttm: Path | None, stm: Path | None, offset: float, speakers: int,
         engines: tuple[str, ...]) -> None:
    import torch

    if hasattr(os, "sched_setaffinity") and len(os.sched_getaffinity(0)) > THREADS:
        os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[:THREADS])
    torch.set_num_threads(THREADS)
    print(f"load average {os.getloadavg()[0]:.1f} on {len(os.sched_getaffinity(0))} cores "
          "(a shared machine: timings are upper bounds)")
    engines = engines or ("whisper-base", "pocketsphinx")
    if wav:
        if rttm is None:
            raise click.UsageError("--wav needs --rttm")
        cases = [(wav.name, wav, rttm, stm, offset, speakers)]
    else:
        ami = REAL / "ami_meeting"
        clip = read_wav(ami / "IB4002_clip.wav")
        at, score = find_offset(clip, ami / "IB4002_full_meeting.rttm", 1000, 1060)
        print(f"IB4002 clip: the VAD's speech matches the meeting's RTTM best at {at:.2f} s "
              f"(F1 {score:.3f})")
        cases = [("pyannote_sample (2 speakers)", REAL / "pyannote_sample.wav",
                  REAL / "pyannote_sample.rttm", REAL / "pyannote_sample.stm", 0.0, 2),
                 ("AMI IB4002 clip (4 people)", ami / "IB4002_clip.wav",
                  ami / "IB4002_full_meeting.rttm", None, at, 4)]
    for name, w, r, s, off, n in cases:
        audio = read_wav(w)
        turns = rttm_turns(r, off, audio.duration_s)
        speech = frames(Vad().segments(audio.samples), audio.duration_s)
        print(f"\n{name}: {audio.duration_s:.1f} s, {len({t[2] for t in turns})} speakers in "
              f"the reference; VAD F1 {f1(speech, frames(turns, audio.duration_s)):.3f}")
        for spec in engines:
            measure(spec, name, audio, turns, stm_words(s) if s else None, n)


if __name__ == "__main__":
    main()
