"""The on-disk cache of decoded sessions and frozen features: content-keyed, atomic.

Entries are ``.npz`` files (no pickle) under ``$MHRI_CACHE`` or ~/.cache/mhri-replay,
keyed by the sha256 of a log's bytes, what is cached and its settings; a writer
renames a finished file into place, so readers never see half an entry and several
processes can share the cache.

An entry is untrusted input like any file (another process, a full disk or a person can
leave anything there): ``load_npz`` checks its zip structure, each array's header
(dtype, shape) against what the reader expects and the total uncompressed size before
any array is read, and the reader checks the metadata's types. An entry that fails is
discarded with a one-line warning and rebuilt; it never allocates more than its honest
size.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import sys
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from mhri_replay.core.errors import LogError, MhriError, OutputError, printable
from mhri_replay.core.files import open_input
from mhri_replay.core.limits import MAX_CACHE_ENTRY_BYTES, MAX_LOG_BYTES
from mhri_replay.core.outputs import atomic_path

# An array's expected dtype and shape; None in a shape is any length up to the bound.
ArraySpec = tuple[str, tuple[int | None, ...]]
MAX_META_CHARS = 64 << 20  # a cache entry's JSON metadata: texts of 100,000 utterances
MAX_META_DEPTH = 8  # the metadata is a flat map of lists


class BadEntry(Exception):
    """A cache entry that fails validation; ``str()`` says why."""


def warn(line: str) -> None:
    """One warning line on stderr (the caches cannot reach the command's echo)."""
    print(f"warning: {line}", file=sys.stderr, flush=True)


# Bump when the arrays written to the cache change meaning.
CACHE_VERSION = 3  # 3: head crops from face tracks where a log has no calibration


def _cache_dir() -> Path:
    return Path(os.environ.get("MHRI_CACHE") or Path.home() / ".cache" / "mhri-replay")


def cache_root() -> Path:
    """The cache's folder: ``$MHRI_CACHE`` or ~/.cache/mhri-replay."""
    return _cache_dir()


def file_sha256(
    path: Path,
    what: str = "session log",
    limit: int = MAX_LOG_BYTES,
    error: type[MhriError] = LogError,
) -> str:
    """The SHA-256 of a file read through the checked opener (``core.files``), in blocks."""
    h = hashlib.sha256()
    with open_input(path, what, limit, error) as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _header(z: zipfile.ZipFile, info: zipfile.ZipInfo) -> tuple[np.dtype, tuple[int, ...]]:
    """The dtype and shape an ``.npy`` member states, read from its header only."""
    fmt = np.lib.format
    with z.open(info) as f:
        version = fmt.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(f, max_header_size=10_000)
        elif version == (2, 0):
            shape, fortran, dtype = fmt.read_array_header_2_0(f, max_header_size=10_000)
        else:
            raise BadEntry(f"array {info.filename} has .npy version {version}")
    return dtype, tuple(shape)


def _check_array(
    name: str, dtype: np.dtype, shape: tuple[int, ...], spec: ArraySpec, bound: int
) -> None:
    want_dtype, want_shape = spec
    if want_dtype == "U":  # text of any length up to the metadata's bound
        if dtype.kind != "U" or dtype.itemsize > 4 * MAX_META_CHARS:
            raise BadEntry(f"array '{name}' is {dtype}, not text")
    elif dtype.hasobject or dtype != np.dtype(want_dtype):
        raise BadEntry(f"array '{name}' is {dtype}, not {np.dtype(want_dtype)}")
    if len(shape) != len(want_shape) or any(
        (w is not None and s != w) or not 0 <= s <= bound
        for s, w in zip(shape, want_shape, strict=False)
    ):
        raise BadEntry(f"array '{name}' has shape {shape}, not {want_shape}")


def load_npz(
    path: Path, spec: dict[str, ArraySpec], bound: int = 1 << 31
) -> dict[str, np.ndarray] | None:
    """The arrays of the cache entry ``path`` when it holds exactly those of ``spec``
    (dtype and shape; a None length may be any up to ``bound``); None when there is no
    entry. An entry that fails a check is removed with one warning line and None is
    returned, so that the caller rebuilds it."""
    if not path.exists():
        return None
    try:
        with (
            open_input(path, "cache entry", MAX_CACHE_ENTRY_BYTES) as raw,
            zipfile.ZipFile(raw) as z,
        ):
            infos = {i.filename.removesuffix(".npy"): i for i in z.infolist()}
            if set(infos) != set(spec) or len(infos) != len(z.infolist()):
                raise BadEntry(f"it holds {sorted(infos)[:20]}, not {sorted(spec)}")
            total = 0
            for name, info in infos.items():
                dtype, shape = _header(z, info)
                _check_array(name, dtype, shape, spec[name], bound)
                honest = int(np.prod(shape, dtype=object)) * dtype.itemsize
                # The header and the data: a member that claims more is a bomb or a lie.
                if info.file_size > honest + 4096 or info.file_size < honest:
                    raise BadEntry(
                        f"array '{name}' holds {info.file_size:,} bytes, not the "
                        f"{honest:,} its shape needs"
                    )
                total += info.file_size
                if total > MAX_CACHE_ENTRY_BYTES:
                    raise BadEntry(f"it unpacks to more than {MAX_CACHE_ENTRY_BYTES:,} bytes")
            raw.seek(0)
            with np.load(raw, allow_pickle=False) as npz:
                return {name: npz[name] for name in spec}
    except MhriError as e:
        return discard(path, e.what)
    except (
        BadEntry,
        OSError,
        ValueError,
        EOFError,
        zipfile.BadZipFile,
        zipfile.LargeZipFile,
        NotImplementedError,
        RuntimeError,
    ) as e:
        return discard(path, str(e) or type(e).__name__)


def discard(path: Path, reason: str) -> None:
    """Remove the damaged entry ``path`` with a one-line warning (the caller rebuilds it)."""
    warn(
        f"{path}: damaged cache entry ({printable(' '.join(reason.split()), 200)}); "
        "discarded and rebuilt"
    )
    with contextlib.suppress(OSError):  # a read-only cache: rebuilt each time
        path.unlink(missing_ok=True)
    return None


def meta_json(text: str, check: Callable[[object], bool]) -> dict:
    """An entry's metadata: a JSON object no deeper than ``MAX_META_DEPTH`` that passes
    ``check``; BadEntry otherwise."""
    if len(text) > MAX_META_CHARS:
        raise BadEntry(f"its metadata is {len(text):,} characters")
    # The depth before json.loads recurses into it: brackets outside strings.
    bare = re.sub(r'"(?:[^"\\]|\\.)*"', "", text).encode()
    b = np.frombuffer(bare, np.uint8)
    steps = np.isin(b, (91, 123)).astype(np.int32) - np.isin(b, (93, 125))
    if len(steps) and int(np.cumsum(steps).max()) > MAX_META_DEPTH:
        raise BadEntry(f"its metadata is nested deeper than {MAX_META_DEPTH} levels")
    try:
        meta = json.loads(text)
    except (ValueError, RecursionError) as e:
        raise BadEntry(f"its metadata is not JSON ({e})") from None
    if not isinstance(meta, dict) or not check(meta):
        raise BadEntry("its metadata does not have the expected fields and types")
    return meta


def cache_path(fingerprint: str, kind: str, params: dict) -> Path:
    key = hashlib.sha256(
        json.dumps([CACHE_VERSION, fingerprint, kind, params], sort_keys=True).encode()
    ).hexdigest()[:32]
    return _cache_dir() / kind / f"{key}.npz"


def save_npz(path: Path, **arrays: np.ndarray) -> None:
    """Write a cache entry through ``mhri_replay.core.outputs`` (readers never see half a file).
    The cache only saves time: when it cannot be written (a full disk, a read-only
    home) the entry is left out and the command goes on."""
    try:
        with atomic_path(path) as tmp:
            np.savez(tmp, **arrays)
    except OutputError:
        pass
