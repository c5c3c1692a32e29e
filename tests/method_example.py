"""A user's own method, as docs/methods.md shows it: ``--model python:method_example:make``.

It answers whoever spoke last when the turn is a question (ends with '?'), else nobody,
with probabilities: 0.8 on its decision, the rest spread over the other classes."""

from __future__ import annotations

from mhri_replay.engine.methods import decision
from mhri_replay.inputs.session import slot_ids


class QuestionsOnly:
    name = "questions-only"

    def predictions(self, log, speech=None):
        ids = slot_ids(log.info)  # the robot first, then the humans
        classes = ["none", *ids[1:]]
        utterances, _ = log.labels()
        for i, u in enumerate(utterances):
            asked = u.speaker in ids[1:] and u.text.rstrip().endswith("?")
            choice = u.speaker if asked else "none"
            rest = 0.2 / (len(classes) - 1)
            probs = {c: 0.8 if c == choice else rest for c in classes}
            yield decision(u.id, i, () if choice == "none" else (choice,), probs)


def make() -> QuestionsOnly:
    return QuestionsOnly()


def broken():
    raise RuntimeError("this factory fails")


class SpeechSeen(QuestionsOnly):
    """QuestionsOnly that keeps the voice activity each call was given (``SEEN``)."""

    name = "speech-seen"
    SEEN: list = []

    def predictions(self, log, speech=None):
        SpeechSeen.SEEN.append(speech)
        yield from super().predictions(log, speech)


def speech_seen() -> SpeechSeen:
    return SpeechSeen()
