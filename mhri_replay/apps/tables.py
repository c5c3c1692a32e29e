"""The tables and outputs the train and eval commands share: Table I printed, the
command's output paths checked before the work, the table and the rows written."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import click
import pandas as pd

from mhri_replay.core.errors import InputError, printable
from mhri_replay.core.outputs import check_output, json_text, write_text
from mhri_replay.engine.crossval import method_label
from mhri_replay.engine.evaluate import AVERAGING, TIMES_FROM
from mhri_replay.engine.results import RESULT_SUFFIXES, export_results
from mhri_replay.logs.corpus import local_inputs

NAMES = {
    "gaze_rule": "gaze if-then rule",
    "majority": "majority class",
    "text_rule": "text rule (names the robot or '?')",
}


def count(n: int, word: str, words: str | None = None) -> str:
    """``n`` and the word, in the plural unless one: "1 log", "3 logs"."""
    return f"{n} {word if n == 1 else words or word + 's'}"


# The printed table fits this many columns: wider, its columns wrap into blocks, each
# with the methods' names (a terminal of 100 columns shows every block whole).
TABLE_WIDTH = 100


def _col_w(name: str) -> int:
    return max(len(name), 7) + 2  # room for 100.00 and a gap


def _blocks(cols: list[str], name_w: int, width: int = TABLE_WIDTH) -> list[list[str]]:
    """The columns packed in order into blocks that fit ``width`` beside the names."""
    blocks: list[list[str]] = [[]]
    used = name_w
    for c in cols:
        w = _col_w(c)
        if blocks[-1] and used + w > width:
            blocks.append([])
            used = name_w
        blocks[-1].append(c)
        used += w
    return blocks


def print_table(table: dict[str, Any], title: str) -> None:
    cols = [
        "AC (G != L)",
        "AC (G = L)",
        "AC (no gaze)",
        "AC",
        "respond acc.",
        "speaker accuracy",
        "listener F1",
        "model ms (median)",
        "model ms (p99)",
        "total ms (median)",
        "total ms (p99)",
    ]
    if any("no decision" in row for row in table["methods"].values()):
        cols.append("no decision")
    click.echo(f"\nTable I — {title}")
    names = {
        name: printable(NAMES.get(name, method_label(name)), 48)[:48] for name in table["methods"]
    }
    name_w = max([len("method"), *map(len, names.values())]) + 2
    for k, block in enumerate(_blocks(cols, name_w)):
        if k:
            click.echo("")
        click.echo(f"{'method':{name_w}s}" + "".join(f"{c:>{_col_w(c)}s}" for c in block))
        for name, row in table["methods"].items():
            read = TIMES_FROM in row  # its times are a file's, not measured in this run
            cells = "".join(
                f"{row[c]:{_col_w(c) - 1}.2f}*"
                if isinstance(row.get(c), float) and read and " ms " in c
                else f"{row[c]:{_col_w(c)}.2f}"
                if isinstance(row.get(c), float)
                else f"{row[c]:{_col_w(c)}d}"
                if isinstance(row.get(c), int)
                else f"{'-':>{_col_w(c)}s}"
                for c in block
            )
            click.echo(f"{names[name]:{name_w}s}{cells}")
    any_row = next(iter(table["methods"].values()), None)
    if any_row is None:
        click.echo("no scored utterances")
        return
    for name, row in table["methods"].items():
        if TIMES_FROM in row:
            click.echo(
                textwrap.fill(
                    f"* the times of {names[name]} are those written in "
                    f"{row[TIMES_FROM]}, not measured in this run.",
                    TABLE_WIDTH,
                )
            )
    click.echo(
        textwrap.fill(
            f"n = {any_row['n']} scored utterances ({any_row['n (G != L)']} G != L, "
            f"{any_row['n (G = L)']} G = L, {any_row['n (no gaze)']} without a gaze "
            f"annotation); {AVERAGING}.",
            TABLE_WIDTH,
        )
    )


def check_outputs(
    inputs: list[str], files: tuple[str | None, ...] = (), **targets: str | None
) -> None:
    """Every output path of a command checked (and its folder made) before the work:
    none may be an input (a log of the corpus, a list file, one of ``files``: model
    files), a folder or a device; predictions end in .csv or .parquet."""
    logs = local_inputs(inputs, *files)
    for option, target in targets.items():
        if target:
            check_output(target, logs, f"--{option}")
    predictions = targets.get("predictions")
    if predictions and Path(predictions).suffix not in RESULT_SUFFIXES:
        raise InputError(
            f"unknown predictions format: {predictions}",
            "--predictions",
            "end the file name in .csv or .parquet",
        )


def write_outputs(
    table: dict[str, Any], df: pd.DataFrame, json_path: str | None, predictions: str | None
) -> None:
    if json_path:
        write_text(json_path, json_text(table), where="--json")
        click.echo(f"wrote {json_path}")
    if predictions:
        export_results(df, Path(predictions), where="--predictions")
        click.echo(f"wrote {predictions}")
    if table.get("slices"):
        print_slices(table)


def print_slices(table: dict[str, Any]) -> None:
    from mhri_replay.engine.slices import format_slices

    records = table["slices"]
    by = [
        k
        for k in records[0]
        if k not in ("method", "n", "wrong", "AC (G != L)", "AC (G = L)", "AC (no gaze)", "AC")
    ]
    click.echo(
        format_slices(
            records, by, {k: NAMES.get(k, method_label(k)) for k in {r["method"] for r in records}}
        )
    )


PREDICTION_SUFFIXES = RESULT_SUFFIXES


def write_predictions_csv(rows: Path, out: str) -> None:
    """The runner's Parquet table as CSV, a batch at a time (as ``write_outputs`` writes it)."""
    import pyarrow.parquet as pq

    from mhri_replay.core.outputs import atomic_open, spreadsheet_safe
    from mhri_replay.engine.corpus_eval import BATCH_ROWS

    with atomic_open(out, "w", where="--predictions", newline="") as f:
        for k, batch in enumerate(pq.ParquetFile(rows).iter_batches(BATCH_ROWS)):
            spreadsheet_safe(batch.to_pandas()).to_csv(f, header=k == 0, index=False)
