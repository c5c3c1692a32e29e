"""Who spoke, on the real meetings of tests/data/real scored against their reference
turns (RTTM): the transcript's speakers are never worse than the trivial answer (every
utterance to the most talkative voice), with the count given and estimated, and one
person talking alone stays one voice even when two are given."""

from __future__ import annotations

import wave
from pathlib import Path

import numpy as np
import pytest

REAL = Path(__file__).resolve().parents[2] / "tests" / "data" / "real"
FRAME_S = 0.01
# The AMI clip's start in the whole meeting's RTTM (tests/data/real/README.md: found by
# matching the VAD's speech to the RTTM every 10 ms, `python bench/bench_asr.py`).
AMI_OFFSET_S = 1029.31
CLIPS = {
    "pyannote sample": (REAL / "pyannote_sample.wav", REAL / "pyannote_sample.rttm", 0.0),
    "AMI IB4002 clip": (
        REAL / "ami_meeting" / "IB4002_clip.wav",
        REAL / "ami_meeting" / "IB4002_full_meeting.rttm",
        AMI_OFFSET_S,
    ),
}
# The pyannote sample's turns of one speaker alone (speaker90), seconds (its RTTM).
ALONE = [(8.35, 9.92), (11.03, 14.49), (18.59, 21.49), (28.5, 30.0)]


def read(path: Path, a: float = 0.0, b: float | None = None) -> np.ndarray:
    with wave.open(str(path)) as w:
        rate = w.getframerate()
        w.setpos(round(a * rate))
        n = w.getnframes() - round(a * rate) if b is None else round((b - a) * rate)
        assert rate == 16000 and w.getnchannels() == 1
        return np.frombuffer(w.readframes(n), "<i2").astype(np.float32) / 32768


def turns(rttm: Path, offset: float, seconds: float) -> list[tuple[float, float, str]]:
    out = []
    for line in rttm.read_text().splitlines():
        f = line.split()
        a = float(f[3]) - offset
        b = a + float(f[4])
        if b > 0 and a < seconds:
            out.append((max(a, 0.0), min(b, seconds), f[7]))
    return out


def mask(spans, n: int) -> np.ndarray:
    out = np.zeros(n, bool)
    for a, b, *_ in spans:
        out[max(0, round(a / FRAME_S)) : max(0, round(b / FRAME_S))] = True
    return out


def right_share(
    utts: list[tuple[float, float, str]], ref: list[tuple[float, float, str]], seconds: float
) -> float:
    """The share of transcribed speech (10 ms frames inside an utterance and a reference
    turn) whose speaker is right under the best one-to-one mapping of the utterances'
    speakers to the reference's (a frame where two speak is right for either)."""
    from scipy.optimize import linear_sum_assignment

    n = int(np.ceil(seconds / FRAME_S))
    r = np.stack([mask([t for t in ref if t[2] == s], n) for s in sorted({t[2] for t in ref})], 1)
    h = np.stack([mask([u for u in utts if u[2] == s], n) for s in sorted({u[2] for u in utts})], 1)
    spoken = r.any(1) & h.any(1)
    rows, cols = linear_sum_assignment(-(h[spoken].T.astype(float) @ r[spoken]))
    right = np.zeros(n, bool)
    for i, j in zip(rows, cols, strict=True):
        right |= h[:, i] & r[:, j]
    return float(right[spoken].sum() / max(spoken.sum(), 1))


@pytest.fixture(scope="module")
def scored() -> dict[tuple[str, str], tuple[float, float, int]]:
    """(clip, "given" | "estimated") -> (right, trivial, voices), each clip transcribed
    once (Silero VAD, Whisper base) and its speakers attributed both ways."""
    from mhri_replay.inputs.microphone import SPEECH_RATE, Audio
    from mhri_replay.inputs.vad import Vad
    from mhri_replay.recorders.asr import load_engine
    from mhri_replay.recorders.speakers import VoiceEncoder
    from mhri_replay.recorders.transcribe import attribute, hear

    engine, encoder, out = load_engine("whisper-base", "en"), VoiceEncoder(), {}
    for name, (wav, rttm, offset) in CLIPS.items():
        audio = Audio(read(wav), SPEECH_RATE, 0)
        ref = turns(rttm, offset, audio.duration_s)
        heard = hear(audio, Vad(), engine)
        for how, count in (("given", len({t[2] for t in ref})), ("estimated", None)):
            tr = attribute(audio, heard, count, encoder=encoder)
            utts = [(u.start_ns / 1e9, u.end_ns / 1e9, u.speaker) for u in tr.utterances]
            talk = max(
                {s for *_, s in utts}, key=lambda s: sum(b - a for a, b, x in utts if x == s)
            )
            trivial = right_share([(a, b, talk) for a, b, _ in utts], ref, audio.duration_s)
            out[name, how] = (right_share(utts, ref, audio.duration_s), trivial, tr.voices)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("how", ["given", "estimated"])
@pytest.mark.parametrize("clip", list(CLIPS))
def test_who_spoke_is_never_below_the_trivial_answer(scored, clip: str, how: str) -> None:
    """The AMI clip, estimated, fell to 75.3 % against the trivial 82.2 % before voices
    had to earn their cost (its three-person overlap was a voice of its own)."""
    right, trivial, k = scored[clip, how]
    assert right >= trivial, (
        f"{clip}, count {how}: {right:.1%} right with {k} voices, "
        f"the most talkative voice for all {trivial:.1%}"
    )


@pytest.mark.slow
@pytest.mark.parametrize("how", ["given", "estimated"])
def test_who_spoke_beats_the_trivial_answer_by_ten_points_on_average(scored, how: str) -> None:
    right = np.mean([scored[c, how][0] for c in CLIPS])
    trivial = np.mean([scored[c, how][1] for c in CLIPS])
    assert right >= trivial + 0.10, f"count {how}: {right:.1%} against {trivial:.1%}"


@pytest.mark.slow
def test_one_person_alone_stays_one_voice_when_two_are_given() -> None:
    """Speaker90's turns alone (9.4 s of the real sample, joined): at most two voices
    means one here. With a 2 s turn of the other inside, two, each the right one's."""
    from mhri_replay.inputs.vad import Vad
    from mhri_replay.recorders.speakers import voices

    wav = REAL / "pyannote_sample.wav"
    gap = np.zeros(1600, np.float32)
    alone = np.concatenate([x for a, b in ALONE for x in (read(wav, a, b), gap)])
    assert voices(alone, Vad().segments(alone), 2).count == 1
    parts = [read(wav, a, b) for a, b in ALONE]
    other = read(wav, 15.0, 17.0)  # speaker91 alone
    mixed = np.concatenate([parts[0], gap, parts[1], gap, other, gap, parts[2], gap, parts[3]])
    got = voices(mixed, Vad().segments(mixed), 2)
    assert got.count == 2
    at = len(parts[0]) + len(parts[1]) + 2 * len(gap)  # the other's turn, in samples
    inside = (got.centres_s > at / 16000 + 0.5) & (got.centres_s < (at + len(other)) / 16000 - 0.5)
    theirs = np.bincount(got.posterior[inside].argmax(1), minlength=2).argmax()
    outside = (got.centres_s < at / 16000 - 0.5) | (got.centres_s > (at + len(other)) / 16000 + 1)
    assert (got.posterior[outside].argmax(1) != theirs).mean() > 0.9
    assert (got.posterior[inside].argmax(1) == theirs).mean() > 0.9
