"""The label vocabulary: participant slots, response classes, gaze categories, failure kinds.

One home for every name a label, a decision or a failure is spelled with, so the
simulator, the importers, training, evaluation, replay and the viewer cannot drift
apart. Nothing here imports anything of the project.

- Participant slots: slot 0 is the robot, slots 1..MAX_HUMANS the humans in the order
  the session metadata lists them.
- A response class is "none" (``NONE_CLASS``) or a non-empty set of humans; its name
  is ``response_name(ids)``: "+".join(sorted ids), e.g. "A", "B", "A+B".
- A human utterance has one of the paper's three gaze categories, derived from the
  speaker's dominant gaze target and the listeners by ``gaze_category``.
- A wrong response decision is one of three ``FAILURE_KINDS``; ``failure_text`` says
  it as a sentence.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable

# --- participant slots ---------------------------------------------------------------
MAX_HUMANS = 4  # slots of the model for humans
N_SLOTS = 1 + MAX_HUMANS  # robot + up to four humans
ROBOT_SLOT = 0

# --- response classes ----------------------------------------------------------------
NONE_CLASS = "none"  # the robot does not respond


def response_classes(max_humans: int) -> list[tuple[int, ...]]:
    """Response classes as human-slot sets: () is "none", then singles, pairs, ..."""
    humans = range(1, max_humans + 1)
    return [()] + [c for k in range(1, max_humans + 1) for c in itertools.combinations(humans, k)]


def response_name(respond_to: Iterable[str]) -> str:
    """The name of a response: the participant ids it goes to, or "none"."""
    ids = sorted(respond_to)
    return "+".join(ids) if ids else NONE_CLASS


def class_name(slots: tuple[int, ...], ids: list[str]) -> str:
    """The name of a response class (human slots) in a session whose slots are ``ids``."""
    return response_name(ids[s] for s in slots)


def mask_to_slots(mask: int) -> tuple[int, ...]:
    """A response as a bitmask (bit s = slot s) -> its slots."""
    return tuple(s for s in range(N_SLOTS) if mask >> s & 1)


# --- gaze ----------------------------------------------------------------------------
GAZE_NONE = "none"  # gaze target: looking at nobody in particular

GAZE_CONSISTENCY = "consistency"
GAZE_LOOK_WITHOUT_SPEAK = "look_without_speak"
GAZE_SPEAK_WITHOUT_LOOK = "speak_without_look"
GAZE_CATEGORIES = (GAZE_CONSISTENCY, GAZE_LOOK_WITHOUT_SPEAK, GAZE_SPEAK_WITHOUT_LOOK)
GAZE_CATEGORY_NAMES = {
    GAZE_CONSISTENCY: "Consistency",
    GAZE_LOOK_WITHOUT_SPEAK: "Look w/o Speak",
    GAZE_SPEAK_WITHOUT_LOOK: "Speak w/o Look",
}


def gaze_category(gaze_target: str, listeners: Iterable[str]) -> str:
    """The paper's gaze category of a human utterance: looking at whom one speaks to
    (consistency), at someone one does not speak to (look without speak), or at nobody
    while speaking (speak without look)."""
    if gaze_target == GAZE_NONE:
        return GAZE_SPEAK_WITHOUT_LOOK
    return GAZE_CONSISTENCY if gaze_target in tuple(listeners) else GAZE_LOOK_WITHOUT_SPEAK


# --- failures of the response decision ------------------------------------------------
FAILURE_FALSE_RESPONSE = "responded, should not"
FAILURE_MISSED_RESPONSE = "did not respond, should"
FAILURE_WRONG_HUMANS = "responded to the wrong humans"
FAILURE_NO_DECISION = "gave no decision"  # a method without an answer (an LLM's failure)
FAILURE_KINDS = (
    FAILURE_FALSE_RESPONSE,
    FAILURE_MISSED_RESPONSE,
    FAILURE_WRONG_HUMANS,
    FAILURE_NO_DECISION,
)
NO_DECISION = "no decision"  # the response name of a decision that was not made (it has a
# space, so it is no participant id)


def failure_kind(true: str, pred: str) -> str | None:
    """The kind of a response decision ``pred`` against the annotated ``true`` (both
    response names); None when it is right."""
    if true == pred:
        return None
    if pred == NO_DECISION:
        return FAILURE_NO_DECISION
    if true == NONE_CLASS:
        return FAILURE_FALSE_RESPONSE
    if pred == NONE_CLASS:
        return FAILURE_MISSED_RESPONSE
    return FAILURE_WRONG_HUMANS


def failure_text(true: str, pred: str, reason: str = "") -> str:
    """A wrong decision as a sentence naming both sides; "" when it is right. ``reason``:
    why no decision was made, for ``NO_DECISION``."""
    kind = failure_kind(true, pred)
    if kind is None:
        return ""
    if kind == FAILURE_NO_DECISION:
        should = "not respond" if true == NONE_CLASS else f"respond to {true}"
        return f"no decision ({reason or 'no answer'}), should {should}"
    if kind == FAILURE_FALSE_RESPONSE:
        return f"responded to {pred}, should not respond"
    if kind == FAILURE_MISSED_RESPONSE:
        return f"should respond to {true}, did not respond"
    return f"should respond to {true}, responded to {pred}"
