"""The simulated robot's microphone: real speech laid where each simulated person speaks.

Simulated people have no voices, so ``record synth --mic WAV`` borrows them from a real
recording: the speech of WAV (where Silero VAD finds it; its pauses left out) is one
pool, and each utterance gets a stretch of the pool as long as the utterance, from a
place drawn on a random stream of its own (seed, session index), at a level that falls
with the speaker's distance from the robot (the robot's own voice, from a loudspeaker
beside the microphone, is loudest), with 10 ms fades and a faint noise floor. Overlapping
turns overlap in the sound too. Nothing else of a session changes, and without --mic
the files are the same bytes as before the option existed.

The words heard are not the words of the transcript: the sound says when someone
speaks and how loud, not what is said or who.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mhri_replay.core.constants import ROBOT_ID
from mhri_replay.core.errors import InputError
from mhri_replay.inputs.microphone import SPEECH_RATE
from mhri_replay.recorders.formats.audio import probe_wav, read_blocks

MIC_STREAM = 104_729  # the microphone's random stream: (seed, session index, this)
BLOCK_S = 0.1  # seconds of audio a logged block
NOISE = 0.002  # the noise floor's standard deviation (about -54 dB full scale)
FADE_S = 0.01
ROBOT_GAIN = 0.8  # the robot's loudspeaker beside the microphone
HUMAN_GAIN_M = 0.6  # a human's gain is this over their distance in metres (about 0.5 at 1.2 m)
MIN_SPEECH_S = 5.0  # a pool shorter than this repeats itself too often to sound like talk


@dataclass(frozen=True)
class SpeechPool:
    """The speech of a real recording, its pauses cut out."""

    samples: np.ndarray  # (N,) float32 at SPEECH_RATE
    source: str  # the recording's file name
    sha256: str  # of the recording's bytes: which voices a corpus carries

    def describe(self) -> dict[str, object]:
        return {
            "source": self.source,
            "sha256": self.sha256,
            "speech_s": round(len(self.samples) / SPEECH_RATE, 3),
            "how": "real speech laid over each utterance "
            "(mhri_replay/recorders/synth/microphone.py)",
        }


def speech_pool(path: Path) -> SpeechPool:
    """The speech of a 16 kHz mono PCM WAV; InputError when it is not one or holds too
    little speech."""
    from mhri_replay.inputs.vad import Vad

    info = probe_wav(path)
    if (info.sample_rate, info.channels) != (SPEECH_RATE, 1):
        raise InputError(
            f"the recording is {info.sample_rate} Hz, {info.channels} channels",
            str(path),
            "give 16 kHz mono speech (e.g. sox in.wav -r 16000 -c 1 out.wav)",
        )
    pcm = b"".join(block for _, block in read_blocks(info, 0))
    samples = np.frombuffer(pcm, "<i2").astype(np.float32) / 32768.0  # (N,)
    spans = Vad().segments(samples)
    speech = (
        np.concatenate([samples[round(s * SPEECH_RATE) : round(e * SPEECH_RATE)] for s, e in spans])
        if spans
        else samples[:0]
    )
    if len(speech) < MIN_SPEECH_S * SPEECH_RATE:
        raise InputError(
            f"the recording holds {len(speech) / SPEECH_RATE:.1f} s of speech",
            str(path),
            f"give one with at least {MIN_SPEECH_S:.0f} s of speech",
        )
    return SpeechPool(speech, path.name, hashlib.sha256(path.read_bytes()).hexdigest())


def mic_track(
    pool: SpeechPool,
    utterances,
    people: dict,
    epoch_ns: int,
    duration_s: float,
    seed: int,
    index: int,
) -> np.ndarray:
    """(N,) int16 at SPEECH_RATE from the session's start: a stretch of the pool under
    each utterance, over the noise floor."""
    rng = np.random.default_rng([seed, index, MIC_STREAM])
    n = int(round(duration_s * SPEECH_RATE))
    out = rng.normal(0.0, NOISE, n)  # (N,) float64
    fade = int(FADE_S * SPEECH_RATE)
    for u in utterances:
        a = max(0, round((u.start_ns - epoch_ns) / 1e9 * SPEECH_RATE))
        b = min(n, round((u.end_ns - epoch_ns) / 1e9 * SPEECH_RATE))
        if b <= a:
            continue
        start = int(rng.integers(len(pool.samples)))
        piece = np.take(pool.samples, np.arange(start, start + b - a), mode="wrap")
        ramp = np.minimum(1.0, np.minimum(np.arange(b - a) + 1, np.arange(b - a, 0, -1)) / fade)
        distance = float(np.linalg.norm(people[u.speaker].head[:2]))
        gain = ROBOT_GAIN if u.speaker == ROBOT_ID else HUMAN_GAIN_M / max(distance, 0.3)
        out[a:b] += gain * piece * ramp
    return np.clip(np.round(out * 32768.0), -32768, 32767).astype("<i2")


def blocks(track: np.ndarray, epoch_ns: int) -> list[tuple[int, bytes]]:
    """(log time, pcm-s16 bytes) blocks of BLOCK_S seconds, in order."""
    step = int(BLOCK_S * SPEECH_RATE)
    return [
        (epoch_ns + round(k * 1e9 / SPEECH_RATE), track[k : k + step].tobytes())
        for k in range(0, len(track), step)
    ]
