"""The one per-utterance result table: what ``eval --predictions``, ``replay --export``,
``failures`` and ``diff`` write and read, and what ``--model predictions:FILE`` reads back.

One row per utterance of a log and method (the robot's own turns and unannotated
utterances included, with ``scored`` false); the truth columns where the utterance is
annotated; the baselines' decisions (``gaze_rule_pred``, ``text_rule_pred``) where it
is scored. The columns, their types and meaning are in docs/results.md and the JSON
schema docs/results.schema.json (``COLUMNS`` and ``result_schema`` here: the same list, in order).
Slices (``--by KEY``) group the rows by a column: the session's scenario, group size,
transcript source, whether the cameras were seen, the gaze category, or any key of the
session metadata (a column of its own, named by the key).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mhri_replay.core.constants import ROBOT_ID, ROLE_ROBOT, SOURCE_ASR, SOURCE_MANUAL
from mhri_replay.core.errors import InputError
from mhri_replay.core.outputs import atomic_path, spreadsheet_safe
from mhri_replay.core.vocabulary import (
    GAZE_CONSISTENCY,
    NO_DECISION,
    failure_text,
    response_name,
)
from mhri_replay.engine.baselines import gaze_rule, text_rule
from mhri_replay.inputs.session import placeholder_video, robot_names
from mhri_replay.logs.reader import SessionLog

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow as pa

    from mhri_replay.model.predict import Prediction

RESULT_SUFFIXES = (".parquet", ".csv")

# (column, arrow type name) in table order; docs/results.md says what each holds.
COLUMNS: tuple[tuple[str, str], ...] = (
    ("log", "string"),
    ("method", "string"),
    ("session", "string"),
    ("utterance_id", "string"),
    ("index", "int64"),
    ("start_s", "float64"),
    ("end_s", "float64"),
    ("speaker", "string"),
    ("text", "string"),
    ("scored", "bool"),
    ("speaker_true", "string"),
    ("listeners_true", "string"),
    ("listeners_annotated", "bool"),
    ("gaze_target", "string"),
    ("gaze_category", "string"),
    ("aligned", "bool"),
    ("response_true", "string"),
    ("gaze_rule_pred", "string"),
    ("text_rule_pred", "string"),
    ("speaker_pred", "string"),
    ("listeners_pred", "string"),
    ("response_pred", "string"),
    ("response_p", "float64"),
    ("response_true_p", "float64"),
    ("response_probs", "string"),
    ("correct", "bool"),
    ("speaker_correct", "bool"),
    ("listeners_correct", "bool"),
    ("failure", "string"),
    ("no_decision", "bool"),
    ("model_seconds", "float64"),
    ("total_seconds", "float64"),
    ("scenario", "string"),
    ("group_size", "int64"),
    ("transcript", "string"),
    ("video", "string"),
)
COLUMN_NAMES = tuple(c for c, _ in COLUMNS)
# What a session contributes to every row of it: the slices by session.
SESSION_SLICES = ("scenario", "group_size", "transcript", "video")
SLICE_KEYS = (*SESSION_SLICES, "gaze_category")


def result_schema(by: Sequence[str] = (), with_log: bool = True) -> pa.Schema:
    """The table's Arrow schema; ``by``: session-metadata keys asked for as slices, each
    a string column after the others; ``with_log`` False leaves out the ``log`` column
    (the corpus runner adds it in front)."""
    import pyarrow as pa

    fields = [
        (c, getattr(pa, "bool_" if t == "bool" else t)())
        for c, t in COLUMNS
        if with_log or c != "log"
    ]
    fields += [(k, pa.string()) for k in by if k not in COLUMN_NAMES]
    return pa.schema(fields)


def metadata_value(log: SessionLog, key: str) -> str:
    """A session-metadata key's value as text (nested keys with dots: ``a.b``); "(none)"
    when the session does not have it."""
    info = log.info
    if key in INFO_KEYS:
        return str(getattr(info, key)) or "(none)"
    value: Any = info.extra
    for part in key.split("."):
        if not isinstance(value, dict) or part not in value:
            return "(none)"
        value = value[part]
    return value if isinstance(value, str) else json.dumps(value, sort_keys=True)


INFO_KEYS = ("session_id", "scenario", "source", "tool", "created", "format_version")


def metadata_keys(log: SessionLog, nested: bool = True) -> list[str]:
    """The session-metadata keys a log has, nested ones with dots (``a.b``) unless
    ``nested`` is False."""
    keys = [k for k in INFO_KEYS if getattr(log.info, k, "")]

    def walk(value: dict, prefix: str) -> None:
        for k, v in value.items():
            keys.append(prefix + str(k))
            if nested and isinstance(v, dict):
                walk(v, f"{prefix}{k}.")

    walk(log.info.extra, "")
    return keys


def check_metadata_keys(logs: Iterable[SessionLog], by: Sequence[str], where: str = "--by") -> None:
    """Refuse a slice key (no built-in one) that no log has in its session metadata,
    naming the keys they have: a mistyped key would give one "(none)" slice."""
    wanted = [k for k in by if k not in SLICE_KEYS]
    if not wanted:
        return
    seen: dict[str, None] = {}
    top: dict[str, None] = {}
    for log in logs:
        seen.update(dict.fromkeys(metadata_keys(log)))
        top.update(dict.fromkeys(metadata_keys(log, nested=False)))
        wanted = [k for k in wanted if k not in seen]
        if not wanted:
            return
    keys = ", ".join(k for k in top if k not in SLICE_KEYS) or "(none)"
    raise InputError(
        f"no log has the session-metadata key '{wanted[0]}'",
        where,
        f"slice by {', '.join(SLICE_KEYS)} or a key of the logs' metadata: "
        f"{keys} (a nested one as KEY.SUBKEY)",
    )


def transcript_slice(log: SessionLog) -> str:
    """The ``transcript`` slice: ``asr`` for a machine transcript, made by ``record
    transcribe`` (the session's metadata says so) or imported from a speech recogniser's
    output (Whisper, Google: most of its utterances' source is asr); ``manual`` for a
    person's or the simulator's words."""
    if "transcribed" in log.info.extra:
        return SOURCE_ASR
    sources = [u.source for u in log.utterances]
    return SOURCE_ASR if 2 * sources.count(SOURCE_ASR) > len(sources) else SOURCE_MANUAL


def session_columns(log: SessionLog, by: Sequence[str] = ()) -> dict[str, Any]:
    """The columns a session gives each of its rows: the built-in slices, and the
    session-metadata keys of ``by``."""
    info = log.info
    out: dict[str, Any] = {
        "scenario": info.scenario,
        "group_size": len(info.humans),
        "transcript": transcript_slice(log),
        "video": "not seen" if placeholder_video(info) else "seen",
    }
    for key in by:
        if key not in COLUMN_NAMES:
            out[key] = metadata_value(log, key)
    return out


def check_slices(by: Sequence[str], where: str = "--by") -> None:
    """A slice key is a built-in one or a session-metadata key (which any name may be);
    a column of the table that is no slice (``text``, say) is refused."""
    for key in by:
        if key in COLUMN_NAMES and key not in SLICE_KEYS:
            raise InputError(
                f"'{key}' is a column of the result table, not a slice",
                where,
                f"slice by {', '.join(SLICE_KEYS)} or a session-metadata key",
            )


def robot_ids(log: SessionLog) -> set[str]:
    return {ROBOT_ID} | {p.id for p in log.info.participants if p.role == ROLE_ROBOT}


def result_rows(
    log: SessionLog, preds: Sequence[Prediction] | None, method: str = "", by: Sequence[str] = ()
) -> pd.DataFrame:
    """The one table's rows of one log and method: one a row per utterance, in order.
    ``preds`` None gives the truth and baseline columns only; an utterance without a
    prediction is "no decision"."""
    import pandas as pd

    utts, anns = log.labels()
    by_id = {p.utterance_id: p for p in preds or []}
    robots, names = robot_ids(log), robot_names(log.info)
    session = {"session": log.info.session_id or log.path.stem, **session_columns(log, by)}
    rows = []
    for i, u in enumerate(utts):
        a = anns.get(u.id)
        scored = a is not None and a.speaker not in robots
        row: dict[str, Any] = {
            "log": str(log.path),
            "method": method,
            "session": session["session"],
            "utterance_id": u.id,
            "index": i,
            "start_s": log.rel_s(u.start_ns),
            "end_s": log.rel_s(u.end_ns),
            "speaker": u.speaker,
            "text": u.text,
            "scored": scored,
        }
        true = None
        if a is not None:
            true = response_name(a.respond_to)
            row.update(
                speaker_true=a.speaker,
                listeners_true="+".join(sorted(a.listeners)),
                listeners_annotated="listeners" not in (a.extra or {}).get("unannotated", ()),
                gaze_target=a.gaze_target,
                gaze_category=a.gaze_category,
                aligned=None if a.gaze_category is None else a.gaze_category == GAZE_CONSISTENCY,
                response_true=true,
            )
        if scored:
            row.update(
                gaze_rule_pred=response_name(gaze_rule(a)),
                text_rule_pred=response_name(text_rule(u.text, a.speaker, names)),
            )
        if preds is not None:
            p = by_id.get(u.id)
            row.update(prediction_columns(p, true if scored else None, a))
        rows.append({**row, **{k: v for k, v in session.items() if k != "session"}})
    return pd.DataFrame(
        rows,
        columns=[*COLUMN_NAMES, *(k for k in session_columns(log, by) if k not in COLUMN_NAMES)],
    )


def prediction_columns(p: Prediction | None, true: str | None, a) -> dict[str, Any]:
    """A decision's columns (against the annotated ``true`` where there is one)."""
    if p is None:
        p_error, pred = "no prediction", NO_DECISION
        return {
            "response_pred": pred,
            "no_decision": True,
            "listeners_pred": None,
            "response_probs": None,
            "response_p": np.nan,
            "response_true_p": np.nan,
            "model_seconds": np.nan,
            "total_seconds": np.nan,
            **(
                {}
                if true is None
                else {"correct": False, "failure": failure_text(true, pred, p_error)}
            ),
        }
    pred = NO_DECISION if p.error else response_name(p.respond_to)
    probs = p.response_probs
    out: dict[str, Any] = {
        "speaker_pred": p.speaker,
        "listeners_pred": "+".join(sorted(p.listeners)) if p.speaker is not None else None,
        "response_pred": pred,
        "no_decision": bool(p.error),
        "response_probs": json.dumps(probs) if probs else None,
        "response_p": float(probs.get(pred, np.nan)) if probs else np.nan,
        "response_true_p": float(probs.get(true, np.nan)) if probs and true else np.nan,
        "model_seconds": p.model_seconds,
        "total_seconds": p.total_seconds,
        "failure": f"no decision: {p.error}" if p.error else "",
    }
    if true is not None:
        out.update(correct=pred == true, failure=failure_text(true, pred, p.error))
        if p.speaker is not None:
            out.update(
                speaker_correct=p.speaker == a.speaker,
                listeners_correct=set(p.listeners) == set(a.listeners),
            )
    return out


def scored_rows(df: pd.DataFrame) -> pd.DataFrame:
    """The rows Table I counts: human utterances with an annotation."""
    if "scored" not in df:
        return df
    return df[df["scored"].astype(bool)].reset_index(drop=True)


def export_results(
    df: pd.DataFrame, path: Path, inputs: Sequence[str | Path] = (), where: str = "--export"
) -> Path:
    """Write the table as .parquet (with its Arrow schema) or .csv, through
    ``mhri_replay.core.outputs``."""
    import pyarrow as pa

    path = Path(path)
    if path.suffix not in RESULT_SUFFIXES:
        raise InputError(
            f"cannot write a result table to '{path.suffix}'",
            where,
            f"use a file name ending in {' or '.join(RESULT_SUFFIXES)}",
        )
    extra = [c for c in df.columns if c not in COLUMN_NAMES]
    df = df.reindex(columns=[*COLUMN_NAMES, *extra])
    with atomic_path(path, inputs, where) as tmp:
        if path.suffix == ".parquet":
            import pyarrow.parquet as pq

            pq.write_table(
                pa.Table.from_pandas(df, schema=result_schema(extra), preserve_index=False), tmp
            )
        else:
            spreadsheet_safe(df).to_csv(tmp, index=False)
    return path


def read_results(
    path: str | Path, where: str, columns: Sequence[str] | None = None
) -> pd.DataFrame:
    """A result table (.parquet or .csv) as written by ``export_results`` or another
    system, every column as text except the numbers and flags the schema types;
    ``columns``: only these, where the table has them. The file is untrusted
    (``engine.table_reader``): opened through ``core.files``, its rows, columns, row
    groups and cells bounded by ``core.limits`` before they are read."""
    from mhri_replay.engine.table_reader import read_table

    path = Path(path)
    if path.suffix not in RESULT_SUFFIXES:
        raise InputError(
            f"a predictions table is .parquet or .csv, not '{path.suffix}'",
            where,
            "see docs/results.md",
        )
    return read_table(path, where, columns)


__all__ = [
    "COLUMNS",
    "COLUMN_NAMES",
    "RESULT_SUFFIXES",
    "SLICE_KEYS",
    "check_slices",
    "export_results",
    "read_results",
    "result_rows",
    "result_schema",
    "scored_rows",
    "session_columns",
]
