"""A result table from outside (``--model predictions:FILE``), read as untrusted.

The file is opened through ``core.files`` (a FIFO, a device or a folder is its own
line, never "no such file"), at most ``MAX_TABLE_BYTES``, and what it states is checked
before it is read: a Parquet file's rows, columns and row groups from its footer (its
Thrift footer itself read within bounds), the decoded size of the columns read (text
columns are read as dictionaries, so a 13 KB file repeating one megabyte string is
measured, not expanded); a CSV file's rows and columns before it is parsed. Only the
columns asked for are read, and each text cell is at most ``MAX_CELL_CHARS``. A CSV
cell neutralised for spreadsheets (``core.outputs.spreadsheet_cell``) is read back as
the text it was written from.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from mhri_replay.core.errors import InputError, printable
from mhri_replay.core.files import open_input
from mhri_replay.core.limits import (
    MAX_CELL_CHARS,
    MAX_TABLE_BYTES,
    MAX_TABLE_COLUMNS,
    MAX_TABLE_READ_BYTES,
    MAX_TABLE_ROW_GROUPS,
    MAX_TABLE_ROWS,
)
from mhri_replay.core.outputs import cell_text

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow as pa

WHAT = "predictions table"
HINT = "give a .parquet or .csv file as docs/results.md describes"


def _over(what: str, n: int, limit: int, where: str) -> InputError:
    return InputError(
        f"the table has {n:,} {what}, over the limit of {limit:,}",
        where,
        "split the table; see docs/untrusted-input.md",
    )


def _check_shape(rows: int, columns: int, where: str) -> None:
    if rows > MAX_TABLE_ROWS:
        raise _over("rows", rows, MAX_TABLE_ROWS, where)
    if columns > MAX_TABLE_COLUMNS:
        raise _over("columns", columns, MAX_TABLE_COLUMNS, where)


def _check_text(t: pa.Table, where: str) -> pa.Table:
    """Every text column's longest cell and decoded total, measured on its dictionary
    (never expanded) before it is decoded; the columns as plain strings."""
    import pyarrow as pa
    import pyarrow.compute as pc

    total = 0
    out = {}
    for name in t.column_names:
        col = t.column(name)
        if pa.types.is_dictionary(col.type):
            value_type = col.type.value_type
            if (
                pa.types.is_string(value_type)
                or pa.types.is_binary(value_type)
                or pa.types.is_large_string(value_type)
            ):
                for chunk in col.chunks:
                    lengths = pc.binary_length(chunk.dictionary)
                    if len(lengths):
                        longest = pc.max(lengths).as_py() or 0
                        if longest > MAX_CELL_CHARS:
                            raise InputError(
                                f"column '{printable(name, 40)}' holds a cell of "
                                f"{longest:,} bytes, over the {MAX_CELL_CHARS:,} "
                                "byte limit of a cell",
                                where,
                                HINT,
                            )
                        used = pc.sum(pc.take(lengths, chunk.indices)).as_py() or 0
                        total += used
            if total > MAX_TABLE_READ_BYTES:
                raise InputError(
                    f"the table's text decodes to more than {MAX_TABLE_READ_BYTES:,} bytes",
                    where,
                    "split the table; see docs/untrusted-input.md",
                )
            col = col.cast(value_type)
        elif pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
            for chunk in col.chunks:
                lengths = pc.binary_length(chunk)
                longest = (pc.max(lengths).as_py() or 0) if len(lengths) else 0
                if longest > MAX_CELL_CHARS:
                    raise InputError(
                        f"column '{printable(name, 40)}' holds a cell of "
                        f"{longest:,} bytes, over the {MAX_CELL_CHARS:,} byte "
                        "limit of a cell",
                        where,
                        HINT,
                    )
        out[name] = col
    return pa.table(out)


def _parquet(path: Path, where: str, columns: Sequence[str] | None) -> pd.DataFrame:
    import pyarrow.parquet as pq

    with open_input(path, WHAT, MAX_TABLE_BYTES) as f:
        try:
            pf = pq.ParquetFile(
                f,
                thrift_string_size_limit=16 << 20,
                thrift_container_size_limit=1 << 20,
                schema_depth_limit=16,
            )
            md = pf.metadata
        except Exception as e:  # noqa: BLE001 - any reader failure is the file's
            raise InputError(
                f"cannot read the table ({type(e).__name__}: {printable(str(e), 160)})", where, HINT
            ) from None
        _check_shape(md.num_rows, md.num_columns, where)
        if md.num_row_groups > MAX_TABLE_ROW_GROUPS:
            raise _over("row groups", md.num_row_groups, MAX_TABLE_ROW_GROUPS, where)
        names = pf.schema_arrow.names
        wanted = [c for c in names if columns is None or c in columns]
        index = {md.schema.column(k).path: k for k in range(md.num_columns)}
        stated = 0
        for g in range(md.num_row_groups):
            rg = md.row_group(g)
            for c in wanted:
                if c in index:
                    stated += max(rg.column(index[c]).total_uncompressed_size, 0)
        if stated > MAX_TABLE_READ_BYTES:
            raise InputError(
                f"the table's columns state {stated:,} bytes, over the "
                f"{MAX_TABLE_READ_BYTES:,} byte limit",
                where,
                "split the table; see docs/untrusted-input.md",
            )
        text = [
            c
            for c in wanted
            if c in index and md.schema.column(index[c]).physical_type == "BYTE_ARRAY"
        ]
        try:
            f.seek(0)
            t = pq.ParquetFile(
                f,
                read_dictionary=text,
                thrift_string_size_limit=16 << 20,
                thrift_container_size_limit=1 << 20,
                schema_depth_limit=16,
            ).read(columns=wanted)
        except Exception as e:  # noqa: BLE001
            raise InputError(
                f"cannot read the table ({type(e).__name__}: {printable(str(e), 160)})", where, HINT
            ) from None
    import pyarrow as pa

    try:  # a damaged file's dictionary indices may point past its dictionary
        return _check_text(t, where).to_pandas()
    except (pa.ArrowException, ValueError, TypeError) as e:
        raise InputError(
            f"cannot read the table ({type(e).__name__}: {printable(str(e), 160)})", where, HINT
        ) from None


def _csv(path: Path, where: str, columns: Sequence[str] | None) -> pd.DataFrame:
    import pandas as pd

    with open_input(path, WHAT, MAX_TABLE_BYTES) as f:
        data = f.read()
    # Upper bounds, before parsing: a row ends in a newline; a header's cells are its
    # commas and one.
    rows = data.count(b"\n")
    header = data.split(b"\n", 1)[0]
    _check_shape(max(rows - 1, 0), header.count(b",") + 1, where)
    try:
        df = pd.read_csv(
            io.BytesIO(data),
            dtype=str,
            keep_default_na=False,
            usecols=None if columns is None else (lambda c: c in columns),
            encoding="utf-8",
        )
    except Exception as e:  # noqa: BLE001 - any reader failure is the file's
        raise InputError(
            f"cannot read the table ({type(e).__name__}: "
            f"{printable(' '.join(str(e).split()), 160)})",
            where,
            HINT,
        ) from None
    del data
    for c in df.columns:
        longest = int(df[c].str.len().max()) if len(df) else 0
        if longest > MAX_CELL_CHARS:
            raise InputError(
                f"column '{printable(c, 40)}' holds a cell of {longest:,} "
                f"characters, over the {MAX_CELL_CHARS:,} limit of a cell",
                where,
                HINT,
            )
        df[c] = df[c].map(cell_text)
    return df


def read_table(path: Path, where: str, columns: Sequence[str] | None = None) -> pd.DataFrame:
    """The table at ``path`` (.parquet or .csv), bounded as the module docstring says."""
    return (_parquet if path.suffix == ".parquet" else _csv)(path, where, columns)


__all__ = ["read_table"]
