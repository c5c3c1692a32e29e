"""The gaze if-then rule on hand-made annotations."""

from __future__ import annotations

import pytest

from mhri_replay.engine.baselines import gaze_rule, gaze_rule_accuracy
from mhri_replay.logs.format import Annotation


def ann(speaker, gaze, category, respond_to=(), listeners=("robot",)):
    return Annotation(
        "u", speaker, tuple(listeners), gaze, category, bool(respond_to), tuple(respond_to)
    )


def test_rule_responds_to_a_speaker_looking_at_the_robot():
    assert gaze_rule(ann("A", "robot", "consistency")) == ("A",)
    assert gaze_rule(ann("B", "A", "look_without_speak")) == ()
    assert gaze_rule(ann("A", "none", "speak_without_look")) == ()
    assert gaze_rule(ann("robot", "A", None, listeners=("A",))) == ()


def test_accuracy_by_alignment_averages_over_utterances():
    anns = [
        ann("A", "robot", "consistency", ("A",)),  # right
        ann("A", "robot", "consistency"),  # held: wrong
        ann("B", "A", "consistency", listeners=("A",)),  # right
        ann("A", "robot", "consistency", ("A", "B")),  # robot answers both: wrong
        ann("B", "robot", "look_without_speak", listeners=("A",)),  # wrong
        ann("A", "none", "speak_without_look"),  # right: nobody
        ann("robot", "A", None, listeners=("A",)),  # not scored
    ]
    acc = gaze_rule_accuracy(anns)
    assert (acc.n_aligned, acc.n_misaligned, acc.n_all) == (4, 2, 6)
    assert acc.aligned == 0.5 and acc.misaligned == 0.5
    assert acc.all == pytest.approx(3 / 6)
    skewed = gaze_rule_accuracy(anns[:1] + anns[4:5] * 3)
    assert skewed.all == pytest.approx(0.25)  # not the mean of 1.0 and 0.0


def test_accuracy_with_nothing_scored():
    acc = gaze_rule_accuracy([ann("robot", "A", None, listeners=("A",))])
    assert acc.all is None and acc.aligned is None and acc.n_all == 0
