"""The two priors of the paper's KL terms, counted on the training set.

- Speaker transitions: P(speaker_n | speaker_{n-1}) over slots, with a start row for
  the first utterance. Pulling P(speaker) towards it discourages predicting the same
  speaker going on.
- Response statistics: P(response class | the utterance addresses the robot, the
  robot spoke last), over the human utterances with a response label.

Counts carry add-one smoothing so that no class has zero prior mass; at loss time a
row is restricted to the slots and classes of the session and renormalised.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mhri_replay.core.vocabulary import N_SLOTS, ROBOT_SLOT
from mhri_replay.inputs.dataset import IGNORE, SessionData, response_targets

START = N_SLOTS  # row of the speaker table for the session's first utterance


@dataclass
class Priors:
    speaker_transition: np.ndarray  # (S + 1, S) float32: row = previous speaker slot, or START
    response: np.ndarray  # (2, 2, R) float32: [addresses robot, robot spoke last] -> P(class)

    def to_dict(self) -> dict:
        """As tensors, for a torch checkpoint."""
        import torch

        return {
            "speaker_transition": torch.from_numpy(self.speaker_transition),
            "response": torch.from_numpy(self.response),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Priors:
        """From a checkpoint's tensors or a weights-only file's arrays."""

        def array(t) -> np.ndarray:
            return np.array(t.numpy() if hasattr(t, "numpy") else t, np.float32)

        return cls(array(d["speaker_transition"]), array(d["response"]))

    def majority_class(self, allowed: Sequence[int] | None = None) -> int:
        """The most frequent response class of the training set (the majority baseline),
        among ``allowed`` class indices when given (the classes a session can have)."""
        counts = self.response.sum((0, 1))
        if allowed is None:
            return int(counts.argmax())
        return max(allowed, key=lambda k: float(counts[k]))


def context(data: SessionData) -> tuple[np.ndarray, np.ndarray]:
    """(T,) previous-speaker row (START first, from the labels) and (T,) robot-spoke-last
    (from the labels; from the transcript for an unlabelled previous utterance)."""
    prev = np.full(len(data), START, np.int64)
    robot_last = np.zeros(len(data), bool)
    for t in range(1, len(data)):
        s = int(data.speaker[t - 1])
        prev[t] = s if s != IGNORE else START
        robot_last[t] = s == ROBOT_SLOT if s != IGNORE else bool(data.is_robot[t - 1])
    return prev, robot_last


def fit_priors(sessions: list[SessionData], classes: list[tuple[int, ...]]) -> Priors:
    spk = np.ones((N_SLOTS + 1, N_SLOTS))
    rsp = np.ones((2, 2, len(classes)))
    for data in sessions:
        prev, robot_last = context(data)
        targets = response_targets(data, classes)
        for t in range(len(data)):
            if data.speaker[t] != IGNORE:
                spk[prev[t], data.speaker[t]] += 1
            if targets[t] != IGNORE:
                rsp[int(data.addresses_robot[t]), int(robot_last[t]), targets[t]] += 1
    spk /= spk.sum(1, keepdims=True)
    rsp /= rsp.sum(-1, keepdims=True)
    return Priors(spk.astype(np.float32), rsp.astype(np.float32))


def prior_rows(priors: Priors, data: SessionData) -> tuple[np.ndarray, np.ndarray]:
    """Per-utterance prior rows of a session: (T, S) speaker and (T, R) response, each
    restricted to the session's slots and classes by the caller's masks."""
    prev, robot_last = context(data)
    spk = priors.speaker_transition[prev]  # (T, S)
    rsp = priors.response[data.addresses_robot.astype(int), robot_last.astype(int)]
    return spk.astype(np.float32), rsp.astype(np.float32)
