"""One output-path policy for every command that writes a file.

- The target's folder is created when missing; a folder that cannot be created gives
  one line, the same everywhere.
- A target that exists and is not a regular file (a folder, a device such as
  /dev/full, a FIFO, a socket) is refused: nothing is renamed over it. A symbolic link
  is followed, and what it points to must be a regular file or not exist.
- A target that is one of the command's inputs is refused, so nothing read is lost.
- The file is written under a temporary name in the target's folder, flushed to disk
  (fsync) and renamed over the target in one step; on any failure (a full disk, a
  file-size limit, an error, Ctrl-C) the temporary file is removed and the target is
  left as it was.

    with atomic_path("out/model.pt", inputs=[corpus]) as tmp:
        torch.save(obj, tmp)            # writers that take a path
    with atomic_open("table.csv", "w") as f:
        f.write(text)                   # writers that take a file object

``check_output`` runs the same checks up front, so a command can refuse a bad target
before doing minutes of work.
"""

from __future__ import annotations

import errno
import os
import secrets
import stat
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from mhri_replay.core.errors import OutputError

# errno values that mean "no room": the disk, a quota, or a file-size limit (ulimit -f).
_NO_SPACE = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


def _real(path: Path) -> Path:
    """The path a write would land on: symbolic links followed, relative made absolute."""
    return Path(os.path.realpath(path))


def check_output(
    target: str | Path, inputs: Iterable[str | Path] = (), where: str | None = None
) -> Path:
    """Check ``target`` against the policy (see the module docstring) and create its
    folder; returns the resolved target. ``where`` names the option in errors."""
    target = Path(target)
    where = where or str(target)
    real = _real(target)
    try:
        st = os.stat(real)
    except (FileNotFoundError, NotADirectoryError):
        st = None  # a parent that is a file is reported below
    except OSError as e:
        raise OutputError(
            f"cannot use '{target}' as an output ({e.strerror})", where, "give a writable file path"
        ) from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise OutputError(
            f"'{target}' is {kind}; refusing to write onto it",
            where,
            "give a path to a new or regular file",
        )
    for src in inputs:
        src = Path(src)
        same = _real(src) == real
        if not same and st is not None and src.exists():
            try:
                same = os.path.samefile(src, real)
            except OSError:
                same = False
        if same:
            raise OutputError(
                f"'{target}' is also an input; writing it would destroy it",
                where,
                "give another output path",
            )
    try:
        real.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(
            f"cannot create the folder '{real.parent}' ({e.strerror})",
            where,
            "give an output path in a writable folder",
        ) from None
    if not real.parent.is_dir():
        raise OutputError(
            f"'{real.parent}' is not a folder", where, "give an output path in a writable folder"
        )
    _probe(real.parent, target, where)
    return real


def _probe(folder: Path, target: Path, where: str) -> None:
    """Create and remove a hidden file in ``folder``: the one sure test that the file
    can be written there (permissions alone do not tell /proc or a read-only mount)."""
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=".mhri-replay-probe-")
    except OSError as e:
        raise OutputError(
            f"cannot write '{target}' ({e.strerror or e})",
            where,
            "give an output path in a writable folder",
        ) from None
    os.close(fd)
    os.unlink(name)


def check_folder(folder: str | Path, where: str | None = None) -> Path:
    """An output folder (a corpus, a set of parts): created when missing, refused with
    one line when it cannot be, or when the path is a file. Each file written into it
    goes through ``atomic_path``."""
    folder = Path(folder)
    where = where or str(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(
            f"'{folder}' is a file, not a folder",
            where,
            "give a folder path (it is created when missing)",
        ) from None
    except OSError as e:
        raise OutputError(
            f"cannot create the folder '{folder}' ({e.strerror})",
            where,
            "give a folder path in a writable place",
        ) from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(
            f"the folder '{folder}' is not writable",
            where,
            "give a folder path in a writable place",
        )
    return folder


def _fsync(path: Path, directory: bool = False) -> None:
    fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def temp_name(real: Path) -> Path:
    """A hidden sibling of ``real`` that keeps its suffix (some writers look at it) and
    names the writing process (``clean_leftovers``)."""
    return real.with_name(f".{real.stem}.{os.getpid()}-{secrets.token_hex(4)}.tmp{real.suffix}")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True  # another user's process, or a number that is no pid: keep it
    return True


def clean_leftovers(real: Path) -> list[Path]:
    """Remove the temporary files of ``real`` left by a writer that was killed before it
    could (SIGKILL, a power cut): ``temp_name``'s of a process that is no longer
    running, regular files only. A live writer's file is kept."""
    removed = []
    prefix, suffix = f".{real.stem}.", f".tmp{real.suffix}"
    try:
        names = [
            e
            for e in os.scandir(real.parent)
            if e.name.startswith(prefix) and e.name.endswith(suffix)
        ]
    except OSError:
        return removed
    for e in names:
        pid, dash, token = e.name[len(prefix) : len(e.name) - len(suffix)].partition("-")
        if not (
            dash
            and pid.isascii()
            and pid.isdigit()
            and len(token) == 8
            and e.is_file(follow_symlinks=False)
        ) or _alive(int(pid)):
            continue
        try:
            os.unlink(e.path)
            removed.append(Path(e.path))
        except OSError:
            pass
    return removed


def no_space(e: OSError) -> bool:
    return e.errno in _NO_SPACE


@contextmanager
def atomic_path(
    target: str | Path,
    inputs: Iterable[str | Path] = (),
    where: str | None = None,
    may_skip: bool = False,
) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``target`` atomically.
    With ``may_skip`` a body that leaves no file there (it found nothing to write, or
    removed what it wrote) leaves the target as it was."""
    target = Path(target)
    where = where or str(target)
    real = check_output(target, inputs, where)
    clean_leftovers(real)  # of a run of this command that was killed while it wrote
    tmp = temp_name(real)
    try:
        yield tmp
        if not tmp.exists():
            if may_skip:
                return
            raise OutputError("nothing was written", where, "this is a bug; please report it")
        _fsync(tmp)
        os.replace(tmp, real)
        _fsync(real.parent, directory=True)
    except OSError as e:
        if no_space(e):
            raise OutputError(
                f"no space left to write '{target}' ({e.strerror})",
                where,
                "free some disk space (or raise the file-size limit) and run "
                "again; nothing was written",
            ) from None
        if e.filename is not None and Path(e.filename) not in (tmp, real, real.parent):
            raise  # not about the output: the caller's own error (an input, say)
        raise OutputError(
            f"cannot write '{target}' ({e.strerror or e})",
            where,
            "give an output path in a writable folder",
        ) from None
    finally:
        tmp.unlink(missing_ok=True)


@contextmanager
def atomic_open(
    target: str | Path,
    mode: str = "wb",
    inputs: Iterable[str | Path] = (),
    where: str | None = None,
    **kwargs,
) -> Iterator[IO]:
    """``open(target, mode)`` through ``atomic_path``; ``mode`` is "w" or "wb"."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open mode {mode!r}: use 'w' or 'wb'")
    with atomic_path(target, inputs, where) as tmp, open(tmp, mode, **kwargs) as f:
        yield f


def write_text(
    target: str | Path, text: str, inputs: Iterable[str | Path] = (), where: str | None = None
) -> Path:
    with atomic_open(target, "w", inputs, where, encoding="utf-8") as f:
        f.write(text)
    return Path(target)


def write_bytes(
    target: str | Path, data: bytes, inputs: Iterable[str | Path] = (), where: str | None = None
) -> Path:
    with atomic_open(target, "wb", inputs, where) as f:
        f.write(data)
    return Path(target)


# -- JSON that is JSON ------------------------------------------------------------------------
def json_text(value: object, indent: int | None = 2) -> str:
    """``value`` as JSON text that every reader takes: a NaN or an infinity (a method's
    number, a mean of nothing) is ``null``, never Python's bare ``NaN``/``Infinity``."""
    import json
    import math

    def finite(v: object) -> object:
        if isinstance(v, float):
            return v if math.isfinite(v) else None
        if isinstance(v, dict):
            return {k: finite(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [finite(x) for x in v]
        if hasattr(v, "item") and callable(v.item) and getattr(v, "shape", None) == ():
            return finite(v.item())  # a numpy scalar
        return v

    return json.dumps(finite(value), indent=indent, allow_nan=False, default=str)


# -- CSV cells a spreadsheet would run ------------------------------------------------------
# A cell that begins with one of these is a formula to Excel, LibreOffice and Google
# Sheets (OWASP's "CSV injection"): ``=cmd|' /C calc'!A0`` in a transcript would run.
FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def spreadsheet_cell(text: str) -> str:
    """``text`` as a CSV cell no spreadsheet runs: one that begins with a formula
    character is written after a ``'`` (shown, not run), and one that begins with ``'``
    before such a character or another ``'`` gets one more, so ``cell_text`` gives back
    every text exactly."""
    if text[:1] in FORMULA_START or (
        text[:1] == "'" and text[1:2] in (*FORMULA_START, "'") and len(text) > 1
    ):
        return "'" + text
    return text


def cell_text(cell: str) -> str:
    """The text ``spreadsheet_cell`` made ``cell`` from (what ``record import`` and a
    predictions table read back)."""
    if cell[:1] == "'" and len(cell) > 1 and cell[1] in (*FORMULA_START, "'"):
        return cell[1:]
    return cell


def spreadsheet_safe(df):
    """A copy of a pandas frame whose text cells are ``spreadsheet_cell``s (numbers stay
    numbers: ``-1.5`` in a float column is not text)."""
    from pandas.api.types import is_object_dtype, is_string_dtype

    out = df.copy()
    for c in out.columns:
        if is_object_dtype(out[c]) or is_string_dtype(out[c]):
            out[c] = out[c].map(lambda v: spreadsheet_cell(v) if isinstance(v, str) else v)
    return out


__all__ = [
    "FORMULA_START",
    "atomic_open",
    "atomic_path",
    "cell_text",
    "check_folder",
    "check_output",
    "json_text",
    "spreadsheet_cell",
    "spreadsheet_safe",
    "write_bytes",
    "write_text",
]
