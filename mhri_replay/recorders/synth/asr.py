"""ASR-like transcript noise: substitutions, deletions of short words, a few insertions.

The output is lower case without punctuation, as a speech recogniser writes it. The
word error rate is drawn per session (around 0.25) and is higher in overlapping
speech and for the speaker farther from the robot's microphone.
"""

from __future__ import annotations

import numpy as np

# Sound-alike confusions first; otherwise a random word of the simulator's vocabulary.
CONFUSIONS: dict[str, tuple[str, ...]] = {
    "where": ("were", "wear", "we're"),
    "is": ("his", "as"),
    "the": ("a", "this"),
    "shoe": ("show", "shoot"),
    "store": ("story", "stone"),
    "floor": ("flaw", "flower"),
    "robot": ("row bot", "rabbit"),
    "sota": ("soda", "sofa"),
    "excuse": ("excuses",),
    "thanks": ("thank", "tanks"),
    "you": ("your", "u"),
    "can": ("can't", "and"),
    "cafe": ("coffee", "calf"),
    "open": ("opened", "often"),
    "close": ("clothes", "cross"),
    "buy": ("by", "bye"),
    "bye": ("buy", "by"),
    "two": ("to", "too"),
    "right": ("write",),
    "find": ("fine", "mind"),
    "time": ("tie", "tyme"),
    "near": ("here", "nearer"),
    "okay": ("ok", "kay"),
    "shop": ("shot", "chop"),
    "eat": ("it", "each"),
}
FILLER_INSERTS = ("uh", "the", "a", "and", "oh", "mm")
SHORT = 3  # words of this many letters or fewer are the ones an ASR drops


def session_wer(mean: float, spread: float, rng: np.random.Generator) -> float:
    return float(np.clip(rng.normal(mean, spread), 0.0, 0.8))


def normalise(text: str) -> list[str]:
    return [w.strip('.,!?;:"') for w in text.lower().split() if w.strip('.,!?;:"')]


def corrupt(
    text: str, wer: float, vocabulary: list[str], rng: np.random.Generator
) -> tuple[str, float]:
    """Apply noise at rate ``wer``; returns the transcript and its actual error rate."""
    words = normalise(text)
    out: list[str] = []
    errors = 0
    for w in words:
        if rng.random() >= wer:
            out.append(w)
            continue
        errors += 1
        r = rng.random()
        if len(w) <= SHORT and r < 0.45:
            continue  # deleted
        if r < 0.9:
            alts = CONFUSIONS.get(w)
            if alts and rng.random() < 0.7:
                out.append(alts[int(rng.integers(len(alts)))])
            else:
                out.append(vocabulary[int(rng.integers(len(vocabulary)))])
        else:
            out.extend([w, FILLER_INSERTS[int(rng.integers(len(FILLER_INSERTS)))]])
    if not out and words:  # a recogniser returns something for speech it heard
        out = [words[0]]
    return " ".join(out), errors / max(1, len(words))
