"""The on-disk cache of decoded sessions and frozen features: content-keyed, atomic.

Entries are ``.npz`` files (no pickle) under ``$MHRI_CACHE`` or ~/.cache/mhri-replay,
keyed by the sha256 of a log's bytes, what is cached and its settings; a writer
renames a finished file into place, so readers never see half an entry and several
processes can share the cache.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from mhri_replay.core.errors import OutputError
from mhri_replay.logs.outputs import atomic_path

# Bump when the arrays written to the cache change meaning.
CACHE_VERSION = 3  # 3: head crops from face tracks where a log has no calibration


def _cache_dir() -> Path:
    return Path(os.environ.get("MHRI_CACHE") or Path.home() / ".cache" / "mhri-replay")


def cache_root() -> Path:
    """The cache's folder: ``$MHRI_CACHE`` or ~/.cache/mhri-replay."""
    return _cache_dir()


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def cache_path(fingerprint: str, kind: str, params: dict) -> Path:
    key = hashlib.sha256(json.dumps([CACHE_VERSION, fingerprint, kind, params],
                                    sort_keys=True).encode()).hexdigest()[:32]
    return _cache_dir() / kind / f"{key}.npz"


def save_npz(path: Path, **arrays: np.ndarray) -> None:
    """Write a cache entry through ``mhri_replay.logs.outputs`` (readers never see half a file).
    The cache only saves time: when it cannot be written (a full disk, a read-only
    home) the entry is left out and the command goes on."""
    try:
        with atomic_path(path) as tmp:
            np.savez(tmp, **arrays)
    except OutputError:
        pass
