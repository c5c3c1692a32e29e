"""The Python API: ``import mhri_replay as mr`` (docs/python.md).

A small surface over the functions the commands call, for a notebook or a script:

    log = mr.open_log("session.mcap")         # a log: .utterances, .annotations, .participants
    log.frame("utterances")                   # ... or each as a pandas DataFrame
    ev = mr.evaluate(["default", "rule:gaze"], ["corpus/"])
    ev.rows, ev.table                         # the results table, Table I (DataFrames)
    rec = mr.replay("session.mcap", save="session.rrd")   # a Rerun recording
    mr.show(rec)                              # inline in Jupyter (extra: notebook)
    mr.import_bag("robot_bag/", "session.mcap")   # record import --bag

``evaluate`` is ``mhri-replay eval``'s in-process path (``engine.evaluate.evaluate_logs``),
``replay`` is the replay command's core (``apps.replay.replay``) and ``import_bag`` is
``record import --bag`` (``recorders.importer.import_session``); ``models`` takes the
same method specs as ``--model`` (docs/methods.md). Errors are the commands' own
(``mhri_replay.core.errors.MhriError``: what, where and what to do).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mhri_replay.core.errors import MhriError

if TYPE_CHECKING:
    import pandas as pd

    from mhri_replay.apps.replay import ReplayResult
    from mhri_replay.logs.format import Annotation, Participant, SessionInfo, Utterance
    from mhri_replay.logs.reader import SessionLog
    from mhri_replay.recorders.importer import ImportReport

PathLike = str | Path
FRAMES = ("utterances", "annotations", "participants")


@dataclass
class Log:
    """An open session log. ``utterances``, ``annotations`` (utterance id -> its labels)
    and ``participants`` are the log's own records (frozen dataclasses, docs/log-format.md);
    ``frame(name)`` gives each as a DataFrame, times in seconds from the session start."""

    path: Path
    session: SessionLog = field(repr=False)

    @property
    def info(self) -> SessionInfo:
        return self.session.info

    @property
    def participants(self) -> list[Participant]:
        return list(self.session.info.participants)

    @property
    def utterances(self) -> list[Utterance]:
        return list(self.session.utterances)

    @property
    def annotations(self) -> dict[str, Annotation]:
        return dict(self.session.annotations)

    @property
    def duration_s(self) -> float:
        return self.session.duration_s

    def frame(self, name: str = "utterances") -> pd.DataFrame:
        """``utterances`` (one row an utterance, with its annotation's fields beside it, NaN
        where it has none), ``annotations`` or ``participants``, as a DataFrame."""
        import pandas as pd

        from mhri_replay.core.errors import InputError

        if name not in FRAMES:
            raise InputError(f"no frame '{name}'", "Log.frame", f"one of {', '.join(FRAMES)}")
        if name == "participants":
            return pd.DataFrame(
                [asdict(p) for p in self.participants], columns=["id", "role", "name", "position"]
            )
        anns = pd.DataFrame(
            [
                {k: v for k, v in asdict(a).items() if k != "extra"}
                for a in self.annotations.values()
            ],
            columns=[
                "utterance_id",
                "speaker",
                "listeners",
                "gaze_target",
                "gaze_category",
                "respond",
                "respond_to",
            ],
        )
        if name == "annotations":
            return anns
        rel = self.session.rel_s
        utts = pd.DataFrame(
            [
                {
                    "id": u.id,
                    "start_s": rel(u.start_ns),
                    "end_s": rel(u.end_ns),
                    "speaker": u.speaker,
                    "text": u.text,
                    "source": u.source,
                    "confidence": u.confidence,
                }
                for u in self.utterances
            ],
            columns=["id", "start_s", "end_s", "speaker", "text", "source", "confidence"],
        )
        labels = anns.drop(columns="speaker").rename(columns={"utterance_id": "id"})
        return utts.merge(labels, on="id", how="left")

    def __repr__(self) -> str:
        return (
            f"Log({str(self.path)!r}: {self.info.session_id}, {self.duration_s:.1f} s, "
            f"{len(self.utterances)} utterances, {len(self.annotations)} annotated)"
        )


def open_log(path: PathLike) -> Log:
    """One session log, checked as ``mhri-replay info`` checks it (its summary and
    metadata now, its labels when first asked for)."""
    from mhri_replay.logs.reader import SessionLog

    return Log(Path(path), SessionLog(path))


def open_logs(paths: PathLike | Iterable[PathLike]) -> list[Log]:
    """Every log of folders, globs, list files and logs, as the commands find them."""
    from mhri_replay.logs.reader import find_logs

    given = [paths] if isinstance(paths, str | Path) else list(paths)
    return [open_log(p) for p in find_logs([str(p) for p in given])]


@dataclass
class Evaluation:
    """``rows``: the one results table (one row an utterance and method, docs/results.md);
    ``table``: Table I, one row a method (the baselines after the methods asked for);
    ``summary``: the same as ``mhri-replay eval --json`` writes it."""

    rows: pd.DataFrame
    table: pd.DataFrame
    summary: dict[str, Any]


def evaluate(
    models: Sequence[str | Path | None] | str | Path | None,
    logs: PathLike | Log | Iterable[PathLike | Log],
    *,
    hide_speaker: bool = False,
    by: Sequence[str] = (),
) -> Evaluation:
    """Score ``models`` (``--model`` specs: ``default``, a model file, ``rule:gaze``,
    ``predictions:FILE``, ``python:module:Class``, ...; None: the shipped model) on the
    annotated ``logs``, as ``mhri-replay eval`` does in one process (every method timed
    in the same run); ``by``: the ``--by`` slices, in ``summary["slices"]``."""
    import pandas as pd

    from mhri_replay.engine.evaluate import evaluate_logs
    from mhri_replay.engine.methods import resolve_methods
    from mhri_replay.engine.results import check_slices

    check_slices(by, "by")
    specs = [models] if models is None or isinstance(models, str | Path) else list(models)
    methods = resolve_methods(specs or [None], None, hide_speaker)
    rows, summary = evaluate_logs(
        methods, _paths(logs), hide_speaker=hide_speaker, by=tuple(dict.fromkeys(by))
    )
    if by:
        from mhri_replay.engine.slices import slices

        summary["slices"] = slices(rows, tuple(dict.fromkeys(by)))
    table = pd.DataFrame.from_dict(summary["methods"], orient="index")
    table.index.name = "method"
    return Evaluation(rows, table, summary)


def replay(
    logs: PathLike | Log | Iterable[PathLike | Log],
    model: str | Path | None = None,
    save: PathLike | None = None,
    failures_only: bool = False,
    cameras: str = "auto",
) -> ReplayResult:
    """Replay ``logs`` through ``model`` (a ``--model`` spec; None: the shipped model) into
    a Rerun recording, ``save`` (default: beside the first log, as the command does).
    Returns its ``path``, the replayed ``sessions`` and the ``scores`` of the annotated
    utterances (a DataFrame, None when no log is annotated); ``show`` draws it inline."""
    from mhri_replay.apps.replay import replay as replay_core
    from mhri_replay.core.errors import InputError
    from mhri_replay.engine.replay import default_output
    from mhri_replay.logs.reader import SessionLog

    opened = [x.session if isinstance(x, Log) else SessionLog(x) for x in _items(logs)]
    if not opened:
        raise InputError("no session logs given", "replay", "give a log, a folder or a list")
    out = Path(save) if save is not None else default_output(opened)
    if out.suffix != ".rrd":
        raise InputError(
            f"'{out.name}' is not an .rrd file name", "save", "give a path ending in .rrd"
        )
    return replay_core(opened, model, out, failures_only, 0, cameras)


def show(recording: ReplayResult | PathLike, width: int = 1100, height: int = 700) -> Any:
    """The Rerun viewer inline in a Jupyter notebook, with ``recording`` (a ``replay``
    result or an ``.rrd`` file) loaded: the widget of ``rerun-notebook`` (``pip install
    'mhri-replay[notebook]'``). Returns the viewer, which a cell displays."""
    from mhri_replay.core.errors import InputError

    path = Path(getattr(recording, "path", recording))
    if not path.is_file():
        raise InputError("no such recording", str(path), "replay a log first: mr.replay(...)")
    try:
        import rerun as rr
        from rerun.notebook import Viewer
    except ImportError:
        raise InputError(
            "the inline viewer needs rerun-notebook",
            "show",
            "pip install 'mhri-replay[notebook]' (or rerun-notebook==0.41.0); "
            "or open the recording with `rerun FILE.rrd`",
        ) from None
    rec = rr.RecordingStream("mhri-replay", recording_id=path.stem)
    viewer = Viewer(recording=rec, width=width, height=height)
    rec.log_file_from_path(path)
    rec.flush()
    return viewer


def import_bag(
    bag: PathLike,
    out: PathLike,
    participants: PathLike | None = None,
    scene_topic: str | None = None,
    eye_topic: str | None = None,
    speech_topic: str | None = None,
    audio_topic: str | None = None,
    blank_video: str | None = None,
    annotations: PathLike | None = None,
    faces: bool = True,
) -> ImportReport:
    """``mhri-replay record import --bag``: a ROS 1 or ROS 2 bag into the log ``out``.
    Returns the import's report (``describe()`` is the command's line, ``notes`` what was
    taken from which topic, and why)."""
    from mhri_replay.recorders.faces_pass import FaceSettings
    from mhri_replay.recorders.importer import (
        BlankVideo,
        ImportSources,
        bag_options,
        import_session,
    )
    from mhri_replay.recorders.labelling import LabelSources

    src = ImportSources(
        participants=Path(participants) if participants else None,
        labels=LabelSources(annotations=Path(annotations) if annotations else None),
        blank_video=BlankVideo.parse(blank_video) if blank_video else None,
        faces=FaceSettings() if faces else None,
        bag=bag_options(Path(bag), scene_topic, eye_topic, speech_topic, audio_topic, faces),
    )
    return import_session(src, Path(out))


def _items(logs: PathLike | Log | Iterable[PathLike | Log]) -> list[PathLike | Log]:
    if isinstance(logs, str | Path | Log):
        return [logs]
    return list(logs)


def _paths(logs: PathLike | Log | Iterable[PathLike | Log]) -> list[str]:
    return [str(x.path if isinstance(x, Log) else x) for x in _items(logs)]


__all__ = [
    "Evaluation",
    "Log",
    "MhriError",
    "evaluate",
    "import_bag",
    "open_log",
    "open_logs",
    "replay",
    "show",
]
