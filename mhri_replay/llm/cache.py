"""The LLM method's answer cache: one JSON file an answer, content-keyed, atomic.

A long LLM run over a corpus asks once per utterance; each reply is kept under
``$MHRI_CACHE/llm`` (default ~/.cache/mhri-replay/llm), keyed by the sha256 of the
rendered prompt messages, the model, the endpoint and the decoding settings. A second
run, or one after a crash, finds every answer already given and does not ask again.
Only replies are kept: a time-out or a refused connection is asked again next time.
An entry is written under a temporary name, flushed and renamed into place, so a
reader never sees half of one and several processes can share the cache; a damaged
entry (not a regular file, too big, not an answer) is discarded with one warning line
and asked again.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mhri_replay.core.cache import _cache_dir, warn
from mhri_replay.core.errors import MhriError
from mhri_replay.core.files import read_input
from mhri_replay.core.limits import finite_in

CACHE_VERSION = 1
MAX_ENTRY_BYTES = 64 * 1024  # an entry is a short reply and a few numbers
MAX_ANSWER_SECONDS = 24 * 3600.0


@dataclass(frozen=True)
class CachedAnswer:
    reply: str
    seconds: float  # how long the answer took when it was first asked


def answer_key(identity: dict[str, Any], messages: list[dict[str, str]]) -> str:
    """sha256 over the model's identity (model, endpoint, decoding settings) and the
    prompt's messages."""
    blob = json.dumps([CACHE_VERSION, identity, messages], sort_keys=True, ensure_ascii=False)
    return hashlib.sha256(blob.encode()).hexdigest()


class AnswerCache:
    """Answers by key under ``root`` (default: the project's cache folder, ``llm/``)."""

    def __init__(self, root: Path | None = None):
        self.root = root or _cache_dir() / "llm"

    def path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.json"

    def get(self, key: str) -> CachedAnswer | None:
        """The answer stored under ``key``; None when there is none. An entry that is
        not a regular file of at most ``MAX_ENTRY_BYTES`` holding a JSON object with a
        text reply and a finite time is discarded with a one-line warning (and asked
        again)."""
        p = self.path(key)
        if not os.path.lexists(p):
            return None
        try:
            d = json.loads(read_input(p, "answer cache entry", MAX_ENTRY_BYTES).decode("utf-8"))
            reply, seconds = d["reply"], d["seconds"]
            if not isinstance(reply, str) or not finite_in(seconds, 0, MAX_ANSWER_SECONDS):
                raise TypeError("a reply that is not text, or a time out of range")
            return CachedAnswer(reply, float(seconds))
        except MhriError as e:
            return self._discard(p, e.what)
        except (ValueError, KeyError, TypeError, RecursionError) as e:  # UnicodeError too
            return self._discard(p, f"not an answer ({type(e).__name__})")
        except OSError as e:
            return self._discard(p, e.strerror or str(e))

    @staticmethod
    def _discard(p: Path, reason: str) -> None:
        warn(f"{p}: damaged answer cache entry ({reason}); discarded and asked again")
        with contextlib.suppress(OSError):
            p.unlink()
        return None

    def put(self, key: str, answer: CachedAnswer, about: dict[str, Any]) -> None:
        """Store ``answer`` (``about``: what was asked of whom, for a reader of the file).
        Raises OSError when the cache folder cannot be written."""
        p = self.path(key)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.stem}.{secrets.token_hex(4)}.tmp")
        try:
            with open(tmp, "w", encoding="utf-8") as f:
                json.dump(
                    {"reply": answer.reply, "seconds": answer.seconds, **about},
                    f,
                    ensure_ascii=False,
                )
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, p)
        finally:
            tmp.unlink(missing_ok=True)
