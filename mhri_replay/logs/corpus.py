"""A corpus of session logs: which files it names, and a local copy of each to read.

A corpus is given as any mix of

- a folder: the ``.mcap`` files directly inside it, sorted;
- a glob: ``corpus/day-*/*.mcap`` (``**`` recurses on local disks; in a URI only the
  last part of the path may hold wildcards, ``*`` and ``[...]``: a ``?`` there starts
  the URI's query);
- a list file (``.txt`` or ``.list``): one log a line, ``#`` starts a comment, a
  relative entry is relative to the list file's folder;
- a single ``.mcap`` file.

Every path can be local or a URI that ``pyarrow.fs`` understands (``s3://bucket/day/``,
with the usual AWS variables, or ``s3://bucket/day/?endpoint_override=host:9000`` for
an S3-compatible store). The project's own reader does the reading: a remote log is
fetched to a local temporary file first (``local_log``), so a damaged remote log is
met by the same bounded reader, and the same one-line error, as a local one.
"""

from __future__ import annotations

import contextlib
import fnmatch
import glob
import os
import posixpath
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from mhri_replay.core.errors import InputError, LogError, printable
from mhri_replay.core.files import check_input, read_input
from mhri_replay.core.limits import MAX_LIST_BYTES, MAX_LOG_BYTES

LOG_SUFFIX = ".mcap"
LIST_SUFFIXES = (".txt", ".list")
GLOB_CHARS = frozenset("*?[")
# A remote log is copied in pieces this big, so a fetch holds 8 MiB whatever the log's size.
FETCH_CHUNK = 8 << 20
# The stores a corpus may name; any other scheme (file://, gs://, http://) is refused at
# once rather than met by a client that waits on a metadata server or reads a device.
REMOTE_SCHEMES = ("s3", "file")  # file://: local, through the same checks as a path
DEFAULT_REMOTE_TIMEOUT_S = 30.0
FETCH_DEADLINE_FACTOR = 20  # a whole log's fetch: 20 request deadlines (10 min by default)
MAX_ENTRY_CHARS = 4096  # PATH_MAX: a longer line of a list file is no path


def is_uri(spec: str) -> bool:
    return "://" in spec


def remote_timeout_s() -> float:
    """Seconds a remote store has to answer one request (``$MHRI_REMOTE_TIMEOUT``,
    default 30); a request is not tried again, so a store that accepts the connection
    and never answers costs this long, once."""
    raw = os.environ.get("MHRI_REMOTE_TIMEOUT", "")
    try:
        value = float(raw) if raw else DEFAULT_REMOTE_TIMEOUT_S
    except ValueError:
        value = -1.0
    if not 0 < value <= 3600:
        raise InputError(
            f"MHRI_REMOTE_TIMEOUT={raw!r} is not a number of seconds in (0, 3600]",
            "MHRI_REMOTE_TIMEOUT",
            "unset it, or give e.g. 30",
        )
    return value


def _check_scheme(spec: str, where: str = "corpus") -> None:
    scheme = spec.split("://", 1)[0].lower()
    if scheme not in REMOTE_SCHEMES:
        raise InputError(
            f"the URI scheme '{printable(scheme, 20)}' is not supported",
            where,
            f"give a local path, or a URI of {', '.join(REMOTE_SCHEMES)}",
        )


def _local(fs) -> bool:
    import pyarrow.fs as pafs

    return isinstance(fs, pafs.LocalFileSystem)


def _filesystem(spec: str):
    """(pyarrow filesystem, path on it) of a local path or a URI. A remote store's
    requests have a deadline (``remote_timeout_s``) and are not retried."""
    import pyarrow.fs as pafs

    if not is_uri(spec):
        return pafs.LocalFileSystem(), os.path.abspath(os.path.expanduser(spec))
    _check_scheme(spec)
    try:
        fs, path = pafs.FileSystem.from_uri(spec)
    except (ValueError, NotImplementedError, OSError) as e:  # pyarrow.ArrowInvalid is a ValueError
        raise InputError(
            f"not a filesystem path pyarrow can open ({e})",
            spec,
            "give a local path or a URI such as s3://bucket/folder/",
        ) from None
    if isinstance(fs, pafs.S3FileSystem):
        options = fs.__reduce__()[1][0]  # what the URI set: region, endpoint, scheme, ...
        t = remote_timeout_s()
        fs = pafs.S3FileSystem(
            **{
                **options,
                "connect_timeout": t,
                "request_timeout": t,
                "retry_strategy": pafs.AwsStandardS3RetryStrategy(1),
            }
        )
    return fs, path


def _uri(spec: str, path: str) -> str:
    """The corpus entry for ``path`` on the filesystem of ``spec``: a plain path for local
    files, else the URI's scheme (and query, which carries options such as the endpoint)."""
    if not is_uri(spec):
        return path
    scheme, rest = spec.split("://", 1)
    query = rest.split("?", 1)[1] if "?" in rest else ""
    return f"{scheme}://{path}" + (f"?{query}" if query else "")


def _list_dir(fs, path: str, pattern: str = "*" + LOG_SUFFIX) -> list[str]:
    import pyarrow.fs as pafs

    infos = fs.get_file_info(pafs.FileSelector(path, recursive=False))
    return sorted(
        i.path
        for i in infos
        if i.type == pafs.FileType.File and fnmatch.fnmatch(i.base_name, pattern)
    )


def _read_list(fs, path: str, spec: str) -> list[str]:
    """The logs a list file names. A local one is opened by ``core.files`` (a regular
    file, at most ``MAX_LIST_BYTES``). A line that is not the path of a log (a NUL byte,
    longer than a path can be, not ending in .mcap) is refused by its number, without
    echoing it: a list file may be any file, a secret one included."""
    if not _local(fs):
        size = fs.get_file_info(path).size
        if size is None or size > MAX_LIST_BYTES:
            raise InputError(
                f"list file of {size} bytes (at most {MAX_LIST_BYTES})",
                spec,
                "a list file names one log a line; give the logs or a folder",
            )
        with fs.open_input_stream(path) as f:
            raw = f.read(MAX_LIST_BYTES + 1)
        if len(raw) > MAX_LIST_BYTES:
            raise InputError(
                f"list file of more than {MAX_LIST_BYTES} bytes",
                spec,
                "a list file names one log a line; give the logs or a folder",
            )
    else:
        raw = read_input(path, "list file", MAX_LIST_BYTES)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(
            "list file is not UTF-8 text", spec, "a list file names one log a line"
        ) from None
    base = posixpath.dirname(path) if is_uri(spec) else os.path.dirname(path)
    out = []
    for number, line in enumerate(text.splitlines(), 1):
        entry = line.split("#", 1)[0].strip()
        if not entry:
            continue
        if (
            "\0" in entry
            or len(entry) > MAX_ENTRY_CHARS
            or not entry.partition("?")[0].endswith(LOG_SUFFIX)
        ):
            raise InputError(
                f"line {number} of the list file is not the path of a {LOG_SUFFIX} log (not shown)",
                spec,
                "a list file names one .mcap log a line; '#' starts a comment",
            )
        if is_uri(entry):
            _check_scheme(entry, f"{spec}: line {number}")
            out.append(entry)
        elif os.path.isabs(entry):
            out.append(entry)
        else:
            join = posixpath if is_uri(spec) else os.path
            out.append(_uri(spec, join.normpath(join.join(base, entry))))
    return out


def _glob_uri(spec: str) -> list[str]:
    """The files a URI with wildcards in its last part names (a ``?`` in a URI starts its
    query, so the wildcards there are ``*`` and ``[...]``)."""
    scheme, rest = spec.split("://", 1)
    path, _, query = rest.partition("?")
    parent, pattern = path.rsplit("/", 1) if "/" in path else ("", path)
    if GLOB_CHARS & set(parent):
        raise InputError(
            "a remote glob may have wildcards in its last part only",
            spec,
            "list the folders, or give a list file",
        )
    fs, folder = _filesystem(f"{scheme}://{parent}/" + (f"?{query}" if query else ""))
    return [_uri(spec, p) for p in _list_dir(fs, folder, pattern)]


def _expand(spec: str) -> list[str]:
    import pyarrow.fs as pafs

    if is_uri(spec) and GLOB_CHARS & set(spec.split("://", 1)[1].partition("?")[0]):
        found = _glob_uri(spec)
    elif not is_uri(spec) and GLOB_CHARS & set(spec):
        found = sorted(
            p
            for p in glob.glob(os.path.abspath(os.path.expanduser(spec)), recursive=True)
            if os.path.isfile(p)
        )
    else:
        found = None
    if found is not None:
        if not found:
            raise InputError("the glob matches no files", spec, "check the pattern")
        return found
    fs, path = _filesystem(spec)
    info = fs.get_file_info(path)
    if info.type == pafs.FileType.Directory:
        found = [_uri(spec, p) for p in _list_dir(fs, path)]
        if not found:
            raise LogError(f"folder holds no {LOG_SUFFIX} files", spec)
        return found
    if info.type == pafs.FileType.NotFound:
        raise InputError("no such file or folder", spec, "check the path")
    if path.endswith(LIST_SUFFIXES):
        return _read_list(fs, path, spec)
    return [_uri(spec, path)]


def resolve_corpus(specs: Sequence[str]) -> list[str]:
    """The logs a corpus names, in the order given (see the module docstring); an entry
    named twice is kept once, where it first appears."""
    seen: dict[str, None] = {}
    for spec in map(str, specs):
        if "\0" in spec:
            raise InputError(
                "a corpus path holds a NUL byte",
                printable(spec, 200),
                "give the path of a log, a folder, a glob or a list file",
            )
        try:
            entries = _expand(spec)
        except OSError as e:  # a store that cannot be listed or read: network, credentials
            raise InputError(
                f"cannot read the corpus ({' '.join(str(e).split())})",
                spec,
                "check the path, and for a store its URI and credentials",
            ) from None
        for entry in entries:
            seen.setdefault(entry, None)
    if not seen:
        raise InputError("no session logs given", " ".join(map(str, specs)))
    return list(seen)


def local_inputs(specs: Sequence[str | Path], *files: str | Path | None) -> list[Path]:
    """Every local file a command reads, for the output policy (``core.outputs``): the
    corpus specs that are files (logs, list files), the logs that folders, globs and
    list files name, and ``files`` (model files, transcripts; None is left out). A spec
    that cannot be resolved adds only itself: the command reports it when it reads it."""
    out = [Path(f) for f in files if f is not None]
    for spec in map(str, specs):
        if is_uri(spec):
            continue
        out.append(Path(spec))
        with contextlib.suppress(InputError, LogError, OSError, ValueError):  # reported later
            out += [Path(e) for e in resolve_corpus([spec]) if not is_uri(e)]
    return out


@contextmanager
def local_log(entry: str) -> Iterator[Path]:
    """A local path to read the log ``entry``: the file itself when it is local, else a
    temporary copy, removed afterwards."""
    if not is_uri(entry):
        yield Path(entry)
        return
    fs, path = _filesystem(entry)
    if _local(fs):  # file://: a regular file, as any local log
        check_input(path, "session log", MAX_LOG_BYTES, LogError)
    started = time.monotonic()
    fd, tmp = tempfile.mkstemp(prefix="mhri-replay-", suffix=LOG_SUFFIX)
    try:
        try:
            deadline = time.monotonic() + FETCH_DEADLINE_FACTOR * remote_timeout_s()
            with os.fdopen(fd, "wb") as dst, fs.open_input_stream(path) as src:
                while block := src.read(FETCH_CHUNK):
                    dst.write(block)
                    if time.monotonic() > deadline:
                        raise LogError(
                            "the store sends the log too slowly: it was not "
                            f"fetched within {deadline - started:.0f} s",
                            entry,
                            "check the store's network; MHRI_REMOTE_TIMEOUT sets the deadline",
                        )
        except OSError as e:
            raise LogError(
                f"cannot fetch the log ({e})",
                entry,
                "check the URI and the credentials of its store",
            ) from None
        yield Path(tmp)
    finally:
        Path(tmp).unlink(missing_ok=True)


__all__ = ["local_inputs", "local_log", "resolve_corpus"]
