"""The one way an input file is opened: regular files only, sized before they are read.

Every reader (logs, transcripts, annotations, calibration, participant lists, corpus
lists, audio, video, the caches) opens its file here. A path that names a FIFO, a
device (/dev/zero), a socket or a folder is one error line, never a read that blocks
or never ends: the file is opened without blocking and checked with ``fstat`` on the
open descriptor (so a path swapped after the check cannot slip through). Its size is
checked against the reader's limit before anything is read, and a read never takes
more than the limit, even from a file that grows while it is read.

    with open_input(path, "transcript", MAX_INPUT_FILE_BYTES) as f:   # binary, bounded
        data = f.read()
    text = read_input(path, "participant list", limit).decode("utf-8")
    with descriptor_path(path, "video", limit) as name:   # a library that takes a name
        cv2.VideoCapture(name)                              # gets the checked descriptor
"""

from __future__ import annotations

import contextlib
import io
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from mhri_replay.core.errors import InputError, MhriError


class BoundedReader(io.RawIOBase):
    """A read-only binary file whose bytes past ``limit`` are never returned: reading
    there raises ``error`` (the file grew past its limit while it was read)."""

    def __init__(self, raw: io.FileIO, limit: int, error: MhriError):
        self._raw, self._limit, self._error = raw, limit, error

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return self._raw.seekable()

    def fileno(self) -> int:
        return self._raw.fileno()

    def readinto(self, b) -> int:
        left = self._limit - self._raw.tell()
        if left <= 0:
            # One byte past the limit tells a file at its limit from one over it.
            if len(b) and self._raw.read(1):
                raise self._error
            return 0
        return self._raw.readinto(memoryview(b)[: min(len(b), left)])

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._raw.seek(offset, whence)

    def tell(self) -> int:
        return self._raw.tell()

    def close(self) -> None:
        self._raw.close()
        super().close()


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (a named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _open_fd(path: Path, what: str, error: type[MhriError]) -> tuple[int, int]:
    """(descriptor, size) of ``path`` opened read-only, without blocking on a FIFO."""
    where = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except FileNotFoundError:
        raise error("no such file", where, f"check the path of the {what}") from None
    except IsADirectoryError:
        raise error(f"the {what} is a folder, not a file", where, "give a regular file") from None
    except (OSError, ValueError) as e:  # ValueError: a NUL byte in the name
        reason = getattr(e, "strerror", None) or str(e)
        raise error(f"cannot open the {what} ({reason})", where, "check the path") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(
                f"the {what} is {_kind(st.st_mode)}, not a regular file",
                where,
                "give a regular file (copy a stream to a file first)",
            )
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd, st.st_size


def _too_big(
    what: str, size: int | None, limit: int, where: str, error: type[MhriError]
) -> MhriError:
    said = f"is {size:,} bytes, over" if size is not None else "grew while it was read, past"
    return error(
        f"the {what} {said} the {limit:,} byte limit of a {what}",
        where,
        "see docs/untrusted-input.md",
    )


def open_input(
    path: str | Path, what: str, limit: int, error: type[MhriError] = InputError
) -> BoundedReader:
    """``path`` opened for binary reading, at most ``limit`` bytes (see the module
    docstring); ``what`` names the file in errors ("transcript", "session log")."""
    path = Path(path)
    fd, size = _open_fd(path, what, error)
    if size > limit:
        os.close(fd)
        raise _too_big(what, size, limit, str(path), error)
    raw = io.FileIO(fd, "rb", closefd=True)
    return BoundedReader(raw, limit, _too_big(what, None, limit, str(path), error))


def read_input(
    path: str | Path, what: str, limit: int, error: type[MhriError] = InputError
) -> bytes:
    """The bytes of ``path``, read whole through ``open_input``."""
    with open_input(path, what, limit, error) as f:
        return f.read()


def check_input(
    path: str | Path, what: str, limit: int, error: type[MhriError] = InputError
) -> int:
    """The size of ``path`` after the checks of ``open_input``, for a reader that opens
    the file itself (OpenCV, ``wave``, ``mmap``)."""
    with open_input(path, what, limit, error) as f:
        return os.fstat(f.fileno()).st_size


def json_depth(text: str | bytes) -> int:
    """How deep the brackets of a JSON text nest, strings left out: what ``json.loads``
    would recurse into, counted without recursing (a file of 100,000 ``[`` is a
    RecursionError there, a number here)."""
    import re

    import numpy as np

    raw = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text
    bare = re.sub(rb'"(?:[^"\\]|\\.)*"', b"", raw)
    b = np.frombuffer(bare, np.uint8)
    steps = np.isin(b, (91, 123)).astype(np.int32) - np.isin(b, (93, 125))
    return int(np.cumsum(steps).max()) if len(steps) else 0


@contextlib.contextmanager
def descriptor_path(
    path: str | Path, what: str, limit: int, error: type[MhriError] = InputError
) -> Iterator[str]:
    """A name of ``path``'s open, checked descriptor (``open_input``), for a library
    that takes a file name and opens it itself (OpenCV, PyAV): ``/proc/self/fd/N``
    opens the inode that was checked, never the path again, so a path swapped for a
    FIFO after the check cannot reach the library. Where there is no /proc, a private
    copy read from the descriptor. Errors must name ``path``, not this name."""
    with open_input(path, what, limit, error) as f:
        proc = f"/proc/self/fd/{f.fileno()}"
        if os.path.exists(proc):
            yield proc
            return
        with tempfile.TemporaryDirectory(prefix="mhri-input-") as tmp:
            out = Path(tmp) / ("input" + Path(path).suffix[:16])
            with open(out, "xb") as dst:
                while block := f.read(1 << 20):
                    dst.write(block)
            yield str(out)


__all__ = [
    "BoundedReader",
    "check_input",
    "json_depth",
    "open_input",
    "descriptor_path",
    "read_input",
]
