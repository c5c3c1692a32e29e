"""The gaze if-then rule of the paper's baseline, and its accuracy; the text rule.

The text rule, a baseline for transcripts without gaze: respond to the speaker iff
the turn names the robot (its name or "robot") or ends with '?'.

The rule: the robot responds to the speaker when the speaker's annotated gaze target
is the robot, and does not respond otherwise. It sees only the dominant gaze; the
paper reports 30.0 % on misaligned utterances (G != L: Look w/o Speak and Speak w/o
Look), 65.5 % on aligned ones (G = L: Consistency) and 59.5 % on all. "All" here is
the average over all scored utterances (59.5 follows from 30.0 and 65.5 only that
way, with about 17 % misaligned).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from mhri_replay.core.constants import ROBOT_ID
from mhri_replay.core.vocabulary import (
    GAZE_CONSISTENCY,
    GAZE_LOOK_WITHOUT_SPEAK,
    GAZE_SPEAK_WITHOUT_LOOK,
)
from mhri_replay.inputs.session import names_robot
from mhri_replay.logs.format import Annotation

PAPER_GAZE_RULE = {"misaligned": 30.0, "aligned": 65.5, "all": 59.5}  # %, Table I


def gaze_rule(ann: Annotation) -> tuple[str, ...]:
    """Predicted respond_to: (speaker,) if the speaker looks at the robot, else ()."""
    if ann.speaker != ROBOT_ID and ann.gaze_target == ROBOT_ID:
        return (ann.speaker,)
    return ()


def text_rule(text: str, speaker: str, robot: frozenset[str]) -> tuple[str, ...]:
    """Predicted respond_to: (speaker,) if the turn names the robot or ends with '?'."""
    return (speaker,) if names_robot(text, robot) or text.rstrip().endswith("?") else ()


@dataclass(frozen=True)
class RuleAccuracy:
    """Accuracy in [0, 1] (None with no utterances) and the utterance counts."""

    misaligned: float | None
    aligned: float | None
    all: float | None
    n_misaligned: int
    n_aligned: int

    @property
    def n_all(self) -> int:
        return self.n_misaligned + self.n_aligned


def gaze_rule_accuracy(annotations: Iterable[Annotation]) -> RuleAccuracy:
    """Score the gaze rule on human utterances (those with a gaze category): a
    prediction is right when it names exactly the annotated respond_to set. "all" is
    averaged over all scored utterances, not the mean of the two columns."""
    right = {"mis": 0, "ali": 0}
    count = {"mis": 0, "ali": 0}
    for a in annotations:
        if a.gaze_category == GAZE_CONSISTENCY:
            key = "ali"
        elif a.gaze_category in (GAZE_LOOK_WITHOUT_SPEAK, GAZE_SPEAK_WITHOUT_LOOK):
            key = "mis"
        else:
            continue  # robot utterances are not scored
        count[key] += 1
        right[key] += set(gaze_rule(a)) == set(a.respond_to)

    def acc(r: int, n: int) -> float | None:
        return r / n if n else None

    return RuleAccuracy(
        acc(right["mis"], count["mis"]),
        acc(right["ali"], count["ali"]),
        acc(right["mis"] + right["ali"], count["mis"] + count["ali"]),
        count["mis"],
        count["ali"],
    )
