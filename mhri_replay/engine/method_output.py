"""One check of what a method from outside says: a predictions table's rows and a
``python:`` method's ``Prediction``s go through the same ``OutputCheck``.

A method from outside is trusted to run, not to be right. Its decisions are checked
against the log before anything is scored or shown: each names an utterance of the
log, once; a response goes to the session's humans, each once (``A+A``, ``robot`` or a
stranger is refused); response probabilities are finite numbers in [0, 1] of the
session's response classes that sum to 1; timings are finite, in 0..``MAX_DECISION_S``.
A refusal is one ``InputError`` naming the method and the utterance. An utterance
the method gave nothing for is "no decision" (``error`` said), counted in ``missing``
for the method's report, as a table's missing rows are.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Iterator
from typing import Any

from mhri_replay.core.errors import InputError, printable
from mhri_replay.core.limits import MAX_DECISION_S
from mhri_replay.core.vocabulary import class_name, response_classes
from mhri_replay.inputs.session import slot_ids
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.predict import Prediction

PROBABILITY_SUM_TOLERANCE = 1e-3  # float32 softmax outputs sum to 1 within 1e-6
MAX_SHOWN_IDS = 5


def shown_ids(ids: Iterable[str]) -> str:
    """At most ``MAX_SHOWN_IDS`` ids, printable, and how many more."""
    ids = list(ids)
    head = ", ".join(f"'{printable(i, 40)}'" for i in ids[:MAX_SHOWN_IDS])
    return head + (f" and {len(ids) - MAX_SHOWN_IDS} more" if len(ids) > MAX_SHOWN_IDS else "")


def check_probabilities(probs: Any, classes: set[str], what: str, where: str) -> dict[str, float]:
    """``probs`` as class -> probability, each finite in [0, 1], of the session's
    ``classes``, summing to 1; ``InputError`` otherwise."""
    if not isinstance(probs, dict):
        raise InputError(
            f"{what}: response_probs is a {type(probs).__name__}, not a map of "
            "class -> probability",
            where,
            "see docs/methods.md",
        )
    out: dict[str, float] = {}
    for k, v in probs.items():
        if not isinstance(k, str) or k not in classes:
            raise InputError(
                f"{what}: response_probs names '{printable(k, 40)}', not a "
                f"response class of the session ({shown_ids(sorted(classes))})",
                where,
                "name classes as response_pred does: none, A, A+B",
            )
        if (
            isinstance(v, bool)
            or not isinstance(v, int | float)
            or not math.isfinite(v)
            or not 0.0 <= v <= 1.0
        ):
            raise InputError(
                f"{what}: the probability of '{printable(k, 40)}' is "
                f"{printable(repr(v), 40)}, not a number in [0, 1]",
                where,
                "give probabilities that sum to 1",
            )
        out[k] = float(v)
    if out and abs(sum(out.values()) - 1.0) > PROBABILITY_SUM_TOLERANCE:
        raise InputError(
            f"{what}: the response probabilities sum to {sum(out.values()):.6g}, not 1",
            where,
            "give probabilities that sum to 1",
        )
    return out


def check_seconds(value: Any, what: str, where: str) -> float:
    """A timing: NaN (not measured) or a finite number in 0..MAX_DECISION_S."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(
            f"{what} is a {type(value).__name__}, not a number of seconds",
            where,
            "give seconds as a number",
        )
    v = float(value)
    if v != v:
        return v
    if not (math.isfinite(v) and 0.0 <= v <= MAX_DECISION_S):
        raise InputError(
            f"{what} is {printable(repr(value), 40)} s, not in 0..{MAX_DECISION_S:g}",
            where,
            "give the seconds the method took on the utterance",
        )
    return v


class OutputCheck:
    """The checks of the module docstring for one log; ``where`` names the method
    (``--model python:m:make``) in every refusal."""

    def __init__(self, log: SessionLog, where: str):
        self.log, self.where = log, where
        utterances, _ = log.labels()
        self.order = {u.id: k for k, u in enumerate(utterances)}
        self.utterances = utterances
        ids = slot_ids(log.info)
        self.humans = set(ids[1:])
        self.classes = {class_name(c, ids) for c in response_classes(len(ids) - 1)}
        self.seen: set[str] = set()

    def response(self, to: Any, uid: str) -> tuple[str, ...]:
        """A response's humans, each a human of the session, once."""
        what = f"utterance '{printable(uid, 40)}'"
        if isinstance(to, str) or not isinstance(to, Iterable):
            raise InputError(
                f"{what}: respond_to is a {type(to).__name__}, not a tuple of participant ids",
                self.where,
                "see docs/methods.md",
            )
        to = tuple(to)
        if not all(isinstance(p, str) for p in to):
            raise InputError(
                f"{what}: respond_to holds a value that is not a participant id",
                self.where,
                "give participant ids as text",
            )
        if len(set(to)) != len(to):
            raise InputError(
                f"{what} is answered to '{printable('+'.join(to), 80)}': one human twice",
                self.where,
                "name each human once",
            )
        strangers = [p for p in to if p not in self.humans]
        if strangers:
            raise InputError(
                f"{what} is answered to '{printable(strangers[0], 40)}', who is not "
                f"a human of the session (humans: {shown_ids(sorted(self.humans))})",
                self.where,
                "name the session's human participant ids",
            )
        return tuple(sorted(to))

    def utterance(self, uid: Any) -> int:
        """The position of utterance ``uid`` in the log, seen once."""
        if not isinstance(uid, str) or uid not in self.order:
            raise InputError(
                f"utterance '{printable(uid, 40)}' is not in the log {self.log.where}",
                self.where,
                "give one decision an utterance of the log",
            )
        if uid in self.seen:
            raise InputError(
                f"two decisions for utterance '{printable(uid, 40)}' of {self.log.where}",
                self.where,
                "give one decision an utterance",
            )
        self.seen.add(uid)
        return self.order[uid]

    def prediction(self, p: Any) -> Prediction:
        """``p`` checked, its index set from its utterance."""
        if not isinstance(p, Prediction):
            raise InputError(
                f"it yielded a {type(p).__name__}, not a Prediction",
                self.where,
                "yield decision(...) of mhri_replay.engine.methods",
            )
        index = self.utterance(p.utterance_id)
        what = f"utterance '{printable(p.utterance_id, 40)}'"
        if not isinstance(p.error, str):
            raise InputError(
                f"{what}: error is a {type(p.error).__name__}, not text",
                self.where,
                "give '' for a decision, a reason for none",
            )
        to = () if p.error else self.response(p.respond_to, p.utterance_id)
        probs = check_probabilities(p.response_probs, self.classes, what, self.where)
        if p.speaker is not None and not isinstance(p.speaker, str):
            raise InputError(
                f"{what}: speaker is a {type(p.speaker).__name__}, not an id",
                self.where,
                "give a participant id or None",
            )
        if (
            isinstance(p.listeners, str)
            or not isinstance(p.listeners, Iterable)
            or not all(isinstance(x, str) for x in p.listeners)
        ):
            raise InputError(
                f"{what}: listeners is not a tuple of ids",
                self.where,
                "give a tuple of participant ids",
            )
        return dataclasses.replace(
            p,
            index=index,
            respond_to=to,
            respond=bool(to),
            response_probs=probs,
            listeners=tuple(p.listeners),
            model_seconds=check_seconds(p.model_seconds, f"{what}: model_seconds", self.where),
            total_seconds=check_seconds(p.total_seconds, f"{what}: total_seconds", self.where),
        )

    def stream(self, predictions: Iterable[Any], missing_error: str) -> Iterator[Prediction]:
        """Every utterance's checked prediction, in the log's order; one the method gave
        nothing for is no decision (``missing_error``), counted in ``missing``."""
        got: dict[int, Prediction] = {}
        for p in predictions:
            checked = self.prediction(p)
            got[checked.index] = checked
        self.missing = 0
        for k, u in enumerate(self.utterances):
            if k in got:
                yield got[k]
            else:
                self.missing += 1
                yield Prediction(
                    utterance_id=u.id,
                    index=k,
                    speaker_probs={},
                    listener_probs={},
                    response_probs={},
                    speaker=None,
                    listeners=(),
                    respond=False,
                    respond_to=(),
                    scene_feature=None,
                    response_feature=None,
                    model_seconds=float("nan"),
                    total_seconds=float("nan"),
                    error=missing_error,
                )


__all__ = ["OutputCheck", "check_probabilities", "check_seconds", "shown_ids"]
