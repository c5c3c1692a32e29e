"""Problems found in import inputs, collected across all files and reported at once."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mhri_replay.core.errors import MAX_PART_CHARS, InputError, MhriError, printable
from mhri_replay.core.files import read_input
from mhri_replay.core.limits import MAX_INPUT_FILE_BYTES
from mhri_replay.core.outputs import cell_text


@dataclass(frozen=True)
class Problem:
    where: str  # "file:line" or "file: json path"
    what: str

    def __str__(self) -> str:
        return printable(f"{self.where}: {self.what}", 2 * MAX_PART_CHARS)


class Problems:
    """An ordered collection of problems; readers add to it and go on."""

    def __init__(self) -> None:
        self._items: list[Problem] = []

    def add(self, where: str, what: str) -> None:
        self._items.append(Problem(where, what))

    def __iter__(self) -> Iterator[Problem]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __bool__(self) -> bool:
        return bool(self._items)


def read_input_text(
    path: Path, problems: Problems, what: str, encoding: str = "utf-8-sig"
) -> str | None:
    """The text of an input file read whole (a transcript, a participant list, a table),
    or None with the reason in ``problems``. The file is opened by ``core.files``: a FIFO,
    a device or a folder is refused, and a file past ``MAX_INPUT_FILE_BYTES`` is not
    read at all."""
    try:
        data = read_input(path, what, MAX_INPUT_FILE_BYTES)
        # Universal newlines, as open(..., "r") reads text.
        return data.decode(encoding).replace("\r\n", "\n").replace("\r", "\n")
    except MhriError as e:
        problems.add(str(path), e.what)
    except OSError as e:
        problems.add(str(path), f"cannot read the {what} ({e.strerror or e})")
    except UnicodeDecodeError as e:
        problems.add(str(path), f"cannot read the {what} ({e})")
    return None


def csv_rows(rows: Iterator, where: str, problems: Problems) -> Iterator:
    """The rows of a ``csv`` reader, each cell as the text it was written from (a cell
    ``record export`` neutralised for spreadsheets, ``'=...``, is ``=...`` again:
    ``core.outputs.cell_text``); a row the csv module refuses (a field over its 128 KiB
    limit, a NUL byte) ends the file with one problem at its line."""
    try:
        for row in rows:
            if isinstance(row, dict):
                yield {k: cell_text(v) if isinstance(v, str) else v for k, v in row.items()}
            else:
                yield [cell_text(v) if isinstance(v, str) else v for v in row]
    except csv.Error as e:
        line = getattr(rows, "line_num", 0)
        problems.add(f"{where}:{line}", f"cannot read this CSV row ({e})")


def _file_line(p: Problem) -> tuple[str, int]:
    file, _, line = p.where.rpartition(":")
    return (file, int(line)) if line.isdigit() else (p.where, 0)


class InputProblems(InputError):
    """Every problem of an import's inputs. Shown as one line per problem."""

    def __init__(self, problems: Problems | list[Problem]):
        self.problems = sorted(problems, key=_file_line)
        n = len(self.problems)
        super().__init__(
            f"{n} problem{'s' if n != 1 else ''} in the inputs; nothing was written",
            None,
            "fix them, or give --force to write the log without the "
            "utterances and annotations at fault",
        )

    def format(self) -> str:
        return "\n".join([super().format(), *(f"  {p}" for p in self.problems)])
