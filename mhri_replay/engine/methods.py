"""Methods: anything that decides whom the robot responds to, one protocol for all.

A method is given a session's utterances as they arrive (a log, streamed in order)
and returns, for each utterance, a ``Prediction``: the response class probabilities,
or a decision with no probabilities (``response_probs`` empty), optionally the speaker
and listeners it recognised and fused features for the t-SNE view. Every command
(``replay``, ``diff``, ``eval``, ``failures``) takes any method through
``--model SPEC``, resolved here by ``Resolver`` from one table of kinds (``KINDS``: a
prefix, its help, what makes it and which files it reads):

    default | NAME | PATH.pt | PATH.safetensors    the network (``NetworkMethod``)
    rule:gaze | rule:text | rule:majority | rule:never
    llm | llm:URL#MODEL                            the LLM method (``llm.method``)
    predictions:FILE.parquet | FILE.csv            a result table (``PredictionsMethod``)
    python:MODULE:FACTORY                          a user's own class (``UserMethod``)

docs/methods.md has the protocol and an example of ``python:``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import inspect
import json
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from mhri_replay.core.errors import InputError, MhriError, printable
from mhri_replay.core.files import json_depth
from mhri_replay.core.vocabulary import NO_DECISION, NONE_CLASS, class_name, response_classes
from mhri_replay.engine.baselines import gaze_rule, text_rule
from mhri_replay.engine.method_output import (
    OutputCheck,
    check_probabilities,
    check_seconds,
    shown_ids,
)
from mhri_replay.inputs.session import robot_names, slot_ids
from mhri_replay.logs.reader import SessionLog
from mhri_replay.model.predict import Prediction

if TYPE_CHECKING:
    import pandas as pd

    from mhri_replay.inputs.vad import SpeechActivity
    from mhri_replay.llm.method import LlmConfig
    from mhri_replay.model.loaded import LoadedModel

RULES = ("gaze", "text", "majority", "never")


@runtime_checkable
class Method(Protocol):
    """What every command asks of a method."""

    name: str  # shown in tables and recordings
    files: tuple[Path, ...]  # the files it reads (none may be a command's output)
    reference: dict[str, Any] | None  # a t-SNE reference map (a network's), or None

    def check(self, log: SessionLog) -> None:
        """Refuse, before any work, a log the method cannot decide on (one MhriError)."""

    def predictions(
        self,
        log: SessionLog,
        speech: SpeechActivity | None = None,
    ) -> Iterator[Prediction]:
        """One decision per utterance of ``log``, in order, each from utterances 1..n;
        ``speech``: the log's voice activity where the caller computed it."""

    def class_names(self, ids: list[str]) -> list[str]:
        """The response class names of a session whose slots are ``ids`` (t-SNE labels)."""

    def majority(self, ids: list[str]) -> str:
        """The majority baseline's class in a session whose slots are ``ids``."""

    def report(self) -> str | None:
        """One line on what a run did (the LLM's answers, a table's missing rows)."""

    def notes(self) -> list[str]:
        """What a replay with it will lack (a network without a t-SNE map), said first."""

    def describe(self) -> dict[str, Any]:
        """Entries for ``eval --json``'s table after a run (the LLM's prompt and answers)."""

    def portable(self) -> Portable | None:
        """The method as it travels to the corpus runner's workers (pickled to a process
        or a Ray cluster, rebuilt there by ``Portable.build``); None: it runs in this
        process, one log after the other (``corpus_eval.corpus_task``)."""


@runtime_checkable
class Portable(Protocol):
    """A method packed for the corpus runner's workers: a value that pickles, keyed by its
    content (what the workers' prepared method is cached by)."""

    name: str  # the method's name, as the tables show it
    digest: str  # of everything ``build`` reads
    source: str  # what it was made from (a model file's path), for the tables

    def build(self) -> Method:
        """The method again, on a worker."""


def majority_name(loaded: LoadedModel, ids: list[str]) -> str:
    """The majority baseline's decision in a session whose slots are ``ids``: the most
    frequent training class among those the session can have (it may have fewer humans
    than the model)."""
    fits = [k for k, c in enumerate(loaded.classes) if all(s < len(ids) for s in c)]
    return class_name(loaded.classes[loaded.priors.majority_class(fits)], ids)


_DEFAULT: list[LoadedModel] = []


def default_model() -> LoadedModel:
    """The shipped model, loaded once a process (its weights-only file: no torch)."""
    if not _DEFAULT:
        from mhri_replay.model.checkpoint import load_checkpoint

        _DEFAULT.append(load_checkpoint(None))
    return _DEFAULT[0]


class MethodBase:
    """Defaults of the protocol for methods without a network: no files, no t-SNE map,
    the humans' classes by name, the shipped model's majority class."""

    name = "method"
    files: tuple[Path, ...] = ()
    reference = None
    # Whether its decisions' times are measured as it runs; False: read from a file (a
    # table's), which Table I marks as the file's.
    timed = True

    def check(self, log: SessionLog) -> None:
        slot_ids(log.info)  # refuses more humans than the model's slots

    def class_names(self, ids: list[str]) -> list[str]:
        from mhri_replay.core.vocabulary import response_classes

        return [class_name(c, ids) for c in response_classes(len(ids) - 1)]

    def majority(self, ids: list[str]) -> str:
        return majority_name(default_model(), ids)

    def report(self) -> str | None:
        return None

    def notes(self) -> list[str]:
        return []

    def portable(self) -> Portable | None:
        return None

    def describe(self) -> dict[str, Any]:
        return {}


@dataclass
class NetworkMethod(MethodBase):
    """The project's network (a .pt checkpoint or a weights-only .safetensors file),
    streamed as ``model.predict.predict_log`` does."""

    model: LoadedModel
    hide_speaker: bool = False

    def __post_init__(self) -> None:
        self.name = self.model.name
        self.files = (self.model.path,) if self.model.path else ()
        self.reference = self.model.reference

    def check(self, log: SessionLog) -> None:
        self.model.check_fits(log.info, log.where)

    def predictions(
        self,
        log: SessionLog,
        speech: SpeechActivity | None = None,
    ) -> Iterator[Prediction]:
        from mhri_replay.model.predict import predict_log

        return predict_log(self.model, log, self.hide_speaker, speech=speech)

    def class_names(self, ids: list[str]) -> list[str]:
        return self.model.class_names(ids)

    def majority(self, ids: list[str]) -> str:
        return majority_name(self.model, ids)

    def notes(self) -> list[str]:
        if self.model.reference:
            return []
        return [
            f"{self.model.path}: the checkpoint has no t-SNE reference map; the replay "
            "has no t-SNE views"
        ]

    def portable(self) -> Portable | None:
        return NetworkBytes.of(self.model.path, self.hide_speaker) if self.model.path else None


@dataclass(frozen=True)
class NetworkBytes:
    """A network as it travels to the corpus runner's workers: its model file's bytes (the
    workers of a cluster need no copy of the file) and whether the speaker is hidden."""

    name: str  # the model's name, its file's stem
    data: bytes = field(repr=False)
    suffix: str = ".pt"  # of the model file: a torch checkpoint, or a weights-only file
    hide_speaker: bool = False  # leave the transcript's speaker out of the model's inputs
    source: str = field(default="", compare=False)  # the model file's path, as given
    digest: str = ""  # sha256 of ``data`` and the speaker option

    @classmethod
    def of(cls, path: str | Path, hide_speaker: bool = False) -> NetworkBytes:
        from mhri_replay.core.errors import ModelError
        from mhri_replay.core.files import read_input
        from mhri_replay.core.limits import MAX_CHECKPOINT_BYTES

        # Through core.files: a model file swapped for a FIFO since it was loaded is one
        # line, not a read that waits for ever (the workers check these bytes again).
        data = read_input(path, "model file", MAX_CHECKPOINT_BYTES, ModelError)
        digest = hashlib.sha256(data).hexdigest() + (":hidden" if hide_speaker else "")
        return cls(Path(path).stem, data, Path(path).suffix, hide_speaker, str(path), digest)

    def build(self) -> NetworkMethod:
        from mhri_replay.model.checkpoint import load_checkpoint

        with tempfile.TemporaryDirectory(prefix="mhri-replay-") as tmp:
            path = Path(tmp) / f"{self.name}{self.suffix}"  # the stem is the model's name
            path.write_bytes(self.data)
            loaded = load_checkpoint(path)  # predict_log streams on one thread
        loaded.path = Path(self.source)  # the tables name the file given, not the copy
        return NetworkMethod(loaded, self.hide_speaker)


def decision(
    utterance_id: str,
    index: int,
    respond_to: Iterable[str] = (),
    probs: dict[str, float] | None = None,
    seconds: float = 0.0,
    error: str = "",
    speaker: str | None = None,
    listeners: Iterable[str] = (),
) -> Prediction:
    """A ``Prediction`` of a method that gives a decision (and maybe probabilities) but
    no scene recognition and no fused features."""
    to = tuple(sorted(respond_to)) if not error else ()
    return Prediction(
        utterance_id=utterance_id,
        index=index,
        speaker_probs={},
        listener_probs={},
        response_probs=dict(probs or {}),
        speaker=speaker,
        listeners=tuple(listeners),
        respond=bool(to),
        respond_to=to,
        scene_feature=None,
        response_feature=None,
        model_seconds=seconds,
        total_seconds=seconds,
        error=error,
    )


class RuleMethod(MethodBase):
    """A rule as a method: ``gaze`` (respond to the speaker who looks at the robot: it
    reads the annotated gaze, the paper's if-then baseline), ``text`` (respond to the
    speaker when the turn names the robot or ends with '?'), ``majority`` (the shipped
    model's most frequent training class), ``never`` (never respond). A decision with
    no probabilities; the robot's own turns are "none"."""

    def __init__(self, rule: str):
        if rule not in RULES:
            raise InputError(
                f"no rule '{rule}'",
                "--model",
                f"give one of {', '.join('rule:' + r for r in RULES)}",
            )
        self.rule = rule
        self.name = f"rule:{rule}"

    def predictions(
        self,
        log: SessionLog,
        speech: SpeechActivity | None = None,
    ) -> Iterator[Prediction]:
        from mhri_replay.engine.results import robot_ids

        utterances, annotations = log.labels()
        robots, names, ids = robot_ids(log), robot_names(log.info), slot_ids(log.info)
        majority = self.majority(ids) if self.rule == "majority" else ""
        for i, u in enumerate(utterances):
            t0 = time.perf_counter()
            a = annotations.get(u.id)
            to: tuple[str, ...] = ()
            error = ""
            if u.speaker in robots:
                pass  # the robot does not respond to itself
            elif self.rule == "gaze":
                if a is None:
                    error = "no annotation: the gaze rule reads the annotated gaze"
                else:
                    to = gaze_rule(a)
            elif self.rule == "text":
                to = text_rule(u.text, a.speaker if a else (u.speaker or ""), names)
            elif self.rule == "majority":
                to = () if majority == NONE_CLASS else tuple(majority.split("+"))
            yield decision(u.id, i, to, seconds=time.perf_counter() - t0, error=error)


# -- a table of predictions ------------------------------------------------------------------
KEY_COLUMNS = ("session", "log")  # one of them names the log of a row
MAX_PROBS_DEPTH = 4  # response_probs is one object of numbers


class PredictionsMethod(MethodBase):
    """Per-utterance decisions of any system, read from a result table (the one that
    ``eval --predictions`` and ``replay --export`` write; docs/results.md): rows keyed
    by ``session`` (the session id, or the log's file stem) or ``log`` (its path; the
    file name is compared) and ``utterance_id``, the decision in ``response_pred``
    (``respond_to`` is read as its alias), optional ``response_probs`` (JSON: class ->
    probability), ``speaker_pred``, ``listeners_pred``, ``model_seconds`` and
    ``total_seconds``. A table of several methods is read for its first one, or for
    ``FILE#METHOD``. A human turn without a row is "no decision", counted."""

    timed = False  # its model and total seconds are the table's

    def __init__(self, spec: str):
        path, _, wanted = spec.partition("#")
        self.path = Path(path)
        self.where = f"--model predictions:{spec}"
        self.files = (self.path,)
        df = _read_table(self.path, self.where)
        if "method" in df.columns and len(df):
            methods = list(dict.fromkeys(df["method"].astype(str)))
            method = wanted or methods[0]
            if method not in methods:
                raise InputError(
                    f"the table has no rows of method '{printable(method, 80)}'",
                    self.where,
                    f"its methods: {shown_ids(methods)}",
                )
            df = df[df["method"].astype(str) == method]
        elif wanted:
            raise InputError(
                f"the table has no 'method' column to pick '{wanted}' from",
                self.where,
                "leave out #METHOD",
            )
        self.name = printable(f"predictions:{self.path.stem}", 80)
        self.key = "session" if "session" in df.columns else "log"
        keys = (
            df[self.key].astype(str)
            if self.key == "session"
            else df["log"].astype(str).map(lambda p: Path(p).name)
        )
        self.rows: dict[str, dict[str, dict[str, Any]]] = {}
        for k, rec in zip(keys, df.to_dict("records"), strict=True):
            uid = str(rec["utterance_id"])
            per = self.rows.setdefault(k, {})
            if uid in per:
                raise InputError(
                    f"two rows for utterance '{printable(uid, 40)}' of '{printable(k, 80)}'",
                    self.where,
                    "give one prediction an utterance",
                )
            per[uid] = rec
        self.missing = 0  # human turns without a prediction, over the run
        self.missing_logs: list[str] = []

    def _rows_of(self, log: SessionLog) -> dict[str, dict[str, Any]]:
        key = (log.info.session_id or log.path.stem) if self.key == "session" else log.path.name
        rows = self.rows.get(key)
        if rows is None and self.key == "session":
            rows = self.rows.get(log.path.stem)
        return rows or {}

    def check(self, log: SessionLog) -> None:
        super().check(log)
        rows = self._rows_of(log)
        out = OutputCheck(log, self.where)
        unknown = sorted(set(rows) - set(out.order))
        if unknown:
            raise InputError(
                f"{len(unknown)} utterances of the table are not in the log "
                f"{log.where}: {shown_ids(unknown)}",
                self.where,
                "give the table of these logs (keyed by session and utterance_id)",
            )
        for uid, rec in rows.items():  # every value checked before any work
            _row_prediction(rec, uid, 0, out, self.where)

    def predictions(
        self,
        log: SessionLog,
        speech: SpeechActivity | None = None,
    ) -> Iterator[Prediction]:
        from mhri_replay.engine.results import robot_ids

        rows = self._rows_of(log)
        robots = robot_ids(log)
        utterances, _ = log.labels()
        out = OutputCheck(log, self.where)
        missing = 0
        for i, u in enumerate(utterances):
            rec = rows.get(u.id)
            if rec is None:
                if u.speaker in robots:
                    yield decision(u.id, i)
                else:
                    missing += 1
                    yield decision(u.id, i, error="no prediction in the table")
                continue
            yield _row_prediction(rec, u.id, i, out, self.where)
        if missing:
            self.missing += missing
            self.missing_logs.append(log.where)

    def describe(self) -> dict[str, Any]:
        return {"predictions": {"file": str(self.path), "without_prediction": self.missing}}

    def report(self) -> str | None:
        if not self.missing:
            return f"{self.name}: every human turn has a prediction in {self.path}"
        return (
            f"{self.name}: {self.missing} human turns of {len(self.missing_logs)} logs "
            f"have no prediction in {self.path}: scored as no decision"
        )


# The columns a predictions table is read for (only these are read: a table's text
# column may be large).
TABLE_COLUMNS = (
    "method",
    "session",
    "log",
    "utterance_id",
    "response_pred",
    "respond_to",
    "response_probs",
    "speaker_pred",
    "listeners_pred",
    "model_seconds",
    "total_seconds",
    "failure",
)


def _read_table(path: Path, where: str) -> pd.DataFrame:
    from mhri_replay.engine.results import read_results

    df = read_results(path, where, TABLE_COLUMNS)
    if "respond_to" in df.columns and "response_pred" not in df.columns:
        df = df.rename(columns={"respond_to": "response_pred"})
    missing = [c for c in ("utterance_id", "response_pred") if c not in df.columns]
    if not any(k in df.columns for k in KEY_COLUMNS):
        missing.append("session (or log)")
    if missing:
        raise InputError(
            f"the table has no column {', '.join(repr(c) for c in missing)}",
            where,
            "a predictions table has session (or log), utterance_id and "
            "response_pred: see docs/results.md",
        )
    return df


def _row_prediction(
    rec: dict[str, Any], uid: str, index: int, out: OutputCheck, where: str
) -> Prediction:
    """A table row's decision, every value checked (``OutputCheck``: the same checks as a
    ``python:`` method's output)."""
    what = f"utterance '{printable(uid, 40)}'"
    pred = _decision_of(rec)
    error = ""
    if pred == NO_DECISION:
        error = str(rec.get("failure") or "no decision in the table")
        error = error.removeprefix("no decision: ")
    to = () if pred in (NONE_CLASS, NO_DECISION, "") else out.response(pred.split("+"), uid)
    probs = check_probabilities(
        _probs(rec.get("response_probs"), where, uid), out.classes, what, where
    )
    speaker = _text(rec.get("speaker_pred"))
    listeners = _text(rec.get("listeners_pred"))
    p = decision(
        uid,
        index,
        to,
        probs,
        error=error,
        speaker=speaker,
        listeners=filter(None, (listeners or "").split("+")),
    )
    p.model_seconds = check_seconds(
        _number(rec.get("model_seconds"), what, where), f"{what}: model_seconds", where
    )
    p.total_seconds = check_seconds(
        _number(rec.get("total_seconds"), what, where), f"{what}: total_seconds", where
    )
    return p


def _text(value: Any) -> str | None:
    if value is None or (isinstance(value, float) and value != value):
        return None
    return str(value)


def _decision_of(rec: dict[str, Any]) -> str:
    return (_text(rec.get("response_pred")) or "").strip()


def _number(value: Any, what: str, where: str) -> float:
    if value is None or value == "" or (isinstance(value, float) and value != value):
        return float("nan")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise InputError(
            f"{what}: '{printable(value, 40)}' is not a number of seconds",
            where,
            "give seconds as a number, or leave the cell empty",
        ) from None


def _probs(value: Any, where: str, uid: str) -> dict[str, Any]:
    text = _text(value)
    if not text:
        return {}
    what = f"utterance '{printable(uid, 40)}': response_probs"
    if json_depth(text) > MAX_PROBS_DEPTH:
        raise InputError(
            f"{what} is nested deeper than {MAX_PROBS_DEPTH} levels",
            where,
            "give a JSON object of class -> probability",
        )
    try:
        probs = json.loads(text)
    except (ValueError, RecursionError) as e:
        raise InputError(
            f"{what} is not a JSON object of class -> probability ({printable(str(e), 80)})",
            where,
            "see docs/results.md",
        ) from None
    if not isinstance(probs, dict):
        raise InputError(
            f"{what} is not a JSON object of class -> probability (a {type(probs).__name__})",
            where,
            "see docs/results.md",
        )
    return probs


# -- a user's own class --------------------------------------------------------------------
class UserMethod(MethodBase):
    """A user's object (``python:MODULE:FACTORY``, ``FACTORY()`` gives it) with ``name``
    and ``predictions(log)``, yielding ``Prediction``s (``decision`` makes one); the
    other parts of the protocol (``check``, ``class_names``, ``majority``, ``report``,
    ``notes``, ``describe``, ``reference``, ``files``) are its own where it has them,
    ``MethodBase``'s where left out. The user's code is trusted to run, not to be right:
    any failure of it, in any part, is one line naming the method, and its output is
    checked as a predictions table's is (``engine.method_output``)."""

    def __init__(self, spec: str):
        module, _, factory = spec.rpartition(":")
        where = f"--model python:{spec}"
        self.where = where
        if not module or not factory:
            raise InputError(
                "a python method is python:MODULE:FACTORY",
                where,
                "name an importable module and a callable in it",
            )
        try:
            mod = importlib.import_module(module)
        except Exception as e:  # the user's module: any error is its own
            raise InputError(
                f"cannot import {module} ({_failure(e)})", where, "put the module on PYTHONPATH"
            ) from None
        make = getattr(mod, factory, None)
        if not callable(make):
            raise InputError(
                f"{module} has no callable '{factory}'",
                where,
                "name the factory (a class or a function) that makes the method",
            )
        self.obj = self._call(f"{factory}()", make)
        if not callable(self._get("predictions")):
            raise InputError(
                f"{factory}() gives no object with predictions(log)", where, "see docs/methods.md"
            )
        name = self._get("name", factory)
        if not isinstance(name, str) or not name.strip():
            raise InputError(
                f"its name is {printable(repr(name), 40)}, not a text",
                where,
                "give the method a name (a short text)",
            )
        self.name = printable(name, 80)
        self.reference = self._get("reference", None)
        if self.reference is not None and not isinstance(self.reference, dict):
            raise InputError(
                f"its reference is a {type(self.reference).__name__}, not a map",
                where,
                "give no reference, or a t-SNE reference map",
            )
        files = self._get("files", ())
        try:
            self.files = tuple(Path(f) for f in files)
        except TypeError:
            raise InputError(
                "its files are not a list of paths", where, "give files as a tuple of paths"
            ) from None
        self.takes_speech = _takes_speech(self._get("predictions"))
        self.missing = 0
        self.missing_logs: list[str] = []

    def _get(self, part: str, default: Any = None) -> Any:
        """The object's ``part`` (a property that raises is the method's failure)."""
        return self._call(part, getattr, self.obj, part, default)

    def _call(self, part: str, f: Callable[..., Any], *args: Any) -> Any:
        try:
            return f(*args)
        except MhriError:
            raise
        except Exception as e:  # the user's code: any error is its own
            raise InputError(
                f"the method's {part} failed ({_failure(e)})",
                self.where,
                "fix the method (docs/methods.md)",
            ) from None

    def _own(self, part: str, *args: Any) -> tuple[bool, Any]:
        own = self._get(part)
        if own is None:
            return False, None
        if not callable(own):
            raise InputError(
                f"its {part} is a {type(own).__name__}, not a method",
                self.where,
                "see docs/methods.md",
            )
        return True, self._call(f"{part}()", own, *args)

    def check(self, log: SessionLog) -> None:
        has, _ = self._own("check", log)
        if not has:
            super().check(log)

    def predictions(
        self,
        log: SessionLog,
        speech: SpeechActivity | None = None,
    ) -> Iterator[Prediction]:
        out = OutputCheck(log, self.where)
        try:
            args = (log, speech) if self.takes_speech else (log,)
            yielded = list(self._call("predictions()", lambda: list(self.obj.predictions(*args))))
            checked = list(out.stream(yielded, "the method gave no decision"))
        except InputError as e:
            if e.where == self.where:
                raise InputError(f"{log.where}: {e.what}", self.where, e.hint) from None
            raise
        if out.missing:
            self.missing += out.missing
            self.missing_logs.append(log.where)
        yield from checked

    def class_names(self, ids: list[str]) -> list[str]:
        has, names = self._own("class_names", ids)
        if not has:
            return super().class_names(ids)
        if not isinstance(names, list | tuple) or not all(isinstance(n, str) for n in names):
            raise InputError(
                "its class_names() is not a list of texts", self.where, "see docs/methods.md"
            )
        return [printable(n, 80) for n in names]

    def majority(self, ids: list[str]) -> str:
        has, name = self._own("majority", ids)
        if not has:
            return super().majority(ids)
        classes = {class_name(c, ids) for c in response_classes(len(ids) - 1)}
        if not isinstance(name, str) or name not in classes:
            raise InputError(
                f"its majority() is {printable(repr(name), 40)}, not a response "
                f"class of the session ({shown_ids(sorted(classes))})",
                self.where,
                "give a class name: none, A, A+B",
            )
        return name

    def report(self) -> str | None:
        has, line = self._own("report")
        lost = (
            (
                f"{self.name}: {self.missing} utterances of {len(self.missing_logs)} logs got "
                "no prediction from the method: scored as no decision"
            )
            if self.missing
            else None
        )
        if has and line is not None and not isinstance(line, str):
            raise InputError(
                f"its report() is a {type(line).__name__}, not a text",
                self.where,
                "give one line, or None",
            )
        lines = [printable(" ".join(line.split()), 400)] if has and line else []
        return "; ".join([*lines, *([lost] if lost else [])]) or None

    def notes(self) -> list[str]:
        has, notes = self._own("notes")
        if not has or notes is None:
            return []
        if not isinstance(notes, list | tuple) or not all(isinstance(n, str) for n in notes):
            raise InputError(
                "its notes() is not a list of texts", self.where, "give a list of lines"
            )
        return [printable(" ".join(n.split()), 400) for n in notes]

    def describe(self) -> dict[str, Any]:
        has, d = self._own("describe")
        if not has or d is None:
            return {}
        if not isinstance(d, dict):
            raise InputError(
                f"its describe() is a {type(d).__name__}, not a map",
                self.where,
                "give a map of JSON values",
            )
        try:  # what eval --json writes: JSON, finite numbers only
            return json.loads(json.dumps(d, allow_nan=False, default=str))
        except (ValueError, TypeError, RecursionError) as e:
            raise InputError(
                f"its describe() is not JSON ({_failure(e)})",
                self.where,
                "give a map of JSON values (finite numbers)",
            ) from None


def _failure(e: BaseException) -> str:
    return f"{type(e).__name__}: {printable(' '.join(str(e).split()), 160)}"


def _takes_speech(predictions: Callable) -> bool:
    """Whether a user's ``predictions`` has the protocol's second parameter (``speech``;
    docs/methods.md), or only ``log``."""
    try:
        params = inspect.signature(predictions).parameters.values()
    except (TypeError, ValueError):
        return False
    return (
        any(p.kind is p.VAR_POSITIONAL for p in params)
        or len([p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]) >= 2
    )


# -- the kinds of --model SPEC -------------------------------------------------------------
@dataclass(frozen=True)
class Kind:
    """One kind of ``--model SPEC``: ``PREFIX:REST`` (the network: any spec of no other
    prefix), how it is written and what it is (the commands' help), what makes its method
    from ``REST``, and which local files ``REST`` names (no command writes over them)."""

    prefix: str  # "" for the network
    usage: str
    help: str
    make: Callable[[Resolver, str], Method]
    files: Callable[[str], tuple[Path, ...]] = lambda rest: ()


def _network(resolve: Resolver, spec: str) -> Method:
    from mhri_replay.model.checkpoint import load_checkpoint

    if Path(spec).suffix.lower() in (".csv", ".parquet"):
        raise InputError(
            f"'{spec}' is a table, not a model file",
            "--model",
            f"to score the decisions it holds, give --model predictions:{spec}",
        )
    return NetworkMethod(load_checkpoint(None if spec == "default" else spec), resolve.hide_speaker)


KINDS: dict[str, Kind] = {
    k.prefix: k
    for k in (
        Kind(
            "",
            "default, a bundled NAME, PATH.pt or PATH.safetensors",
            "a network; default: the shipped model",
            _network,
            lambda spec: () if spec == "default" else (Path(spec),),
        ),
        Kind("rule", "rule:" + "|".join(RULES), "a rule", lambda _, rest: RuleMethod(rest)),
        Kind(
            "llm",
            "llm or llm:URL#MODEL",
            "the LLM method, as the --llm* options set it",
            lambda resolve, rest: resolve.llm_method(rest),
        ),
        Kind(
            "predictions",
            "predictions:FILE.parquet|csv",
            "a result table, as eval --predictions writes",
            lambda _, rest: PredictionsMethod(rest),
            lambda rest: (Path(rest.partition("#")[0]),),
        ),
        Kind(
            "python",
            "python:MODULE:FACTORY",
            "your own class; see docs/methods.md",
            lambda _, rest: UserMethod(rest),
        ),
    )
}

MODEL_HELP = "A method: " + "; ".join(f"{k.usage} ({k.help})" for k in KINDS.values()) + "."


def kind_of(spec: str | Path | None) -> tuple[Kind, str]:
    """The kind of a ``--model`` spec and the rest of it after ``PREFIX:`` (None:
    the default network; ``llm`` alone: the LLM method)."""
    s = "default" if spec is None else str(spec)
    prefix, colon, rest = s.partition(":")
    if s == "llm" or (colon and prefix in KINDS and prefix):
        return KINDS[prefix], rest
    return KINDS[""], s


def spec_files(specs: Iterable[str | Path | None]) -> list[Path]:
    """The local files ``--model`` specs name (model files, tables), before any is read:
    what a command's outputs may not be."""
    out: list[Path] = []
    for spec in specs:
        kind, rest = kind_of(spec)
        out += kind.files(rest)
    return out


@dataclass
class Resolver:
    """``--model SPEC`` to a method; ``llm``: the configuration the ``--llm*`` options
    made (None: the defaults), which ``llm`` and ``llm:URL#MODEL`` start from."""

    llm: LlmConfig | None = None
    hide_speaker: bool = False
    made: list[Method] = field(default_factory=list)

    def __call__(self, spec: str | Path | None) -> Method:
        kind, rest = kind_of(spec)
        method = kind.make(self, rest)
        self.made.append(method)
        return method

    def llm_method(self, rest: str = "") -> Method:
        from mhri_replay.llm.method import LlmConfig, LlmMethod

        cfg = self.llm or LlmConfig()
        if rest:
            url, _, model = rest.partition("#")
            cfg = dataclasses.replace(cfg, url=url or None, model=model or cfg.model)
        return LlmMethod(cfg)


def resolve_methods(
    specs: Iterable[str | Path | None], llm: LlmConfig | None = None, hide_speaker: bool = False
) -> list[Method]:
    """The methods of ``--model`` (repeatable), then the LLM of the ``--llm*`` options
    where given and no spec named it."""
    resolve = Resolver(llm, hide_speaker)
    specs = list(specs)
    methods = [resolve(s) for s in specs]
    if llm is not None and llm.asked and not any(kind_of(s)[0].prefix == "llm" for s in specs):
        methods.append(resolve.llm_method())
    return methods


def as_method(m: Any, hide_speaker: bool = False) -> Method:
    """A method as it is; a loaded network (``LoadedModel``, what training and the
    Python API hand around) as its ``NetworkMethod``."""
    from mhri_replay.model.loaded import LoadedModel

    return NetworkMethod(m, hide_speaker) if isinstance(m, LoadedModel) else m


def local_files(methods: Iterable[Method]) -> list[Path]:
    """The files the methods read (none may be an output)."""
    return [Path(f) for m in methods for f in m.files]


__all__ = [
    "KINDS",
    "MODEL_HELP",
    "Kind",
    "Method",
    "MethodBase",
    "NetworkBytes",
    "NetworkMethod",
    "Portable",
    "PredictionsMethod",
    "Resolver",
    "RuleMethod",
    "UserMethod",
    "as_method",
    "decision",
    "default_model",
    "kind_of",
    "local_files",
    "majority_name",
    "resolve_methods",
    "spec_files",
]
