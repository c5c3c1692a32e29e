"""A new log from an existing one: every message kept byte for byte, some topics replaced.

``copy_log`` copies each message of a log (its topic, log time and bytes; a topic
this project does not know keeps its schema record), leaves out the topics to be
replaced, and merges in new messages by log time. The new file is written through
``mhri_replay.outputs``: a temporary file, renamed over the target only when complete,
and never onto the log it reads.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from .constants import METADATA_SESSION
from .log_format import SessionInfo
from .log_reader import SessionLog
from .log_writer import SessionWriter
from .outputs import atomic_path

# A message to add: its log time and how to write it.
Addition = tuple[int, Callable[[SessionWriter], None]]


def copy_log(log: SessionLog, out: str | Path, replace: Iterable[str],
                added: Iterable[Addition], info: SessionInfo | None = None,
                where: str | None = None) -> Path:
    """Write ``log`` to ``out`` without the topics in ``replace``, with ``added`` merged in
    (sorted by log time); ``info``: new session metadata (default: the log's own)."""
    replace = set(replace)
    formats = log.channel_formats()
    keep = [t for t in formats if t not in replace]

    def copied() -> Iterator[tuple[int, int, Any]]:
        for msg in log.messages(keep):
            yield msg.log_time_ns, 0, msg

    def new() -> Iterator[tuple[int, int, Any]]:
        for t, write in added:
            yield t, 1, write

    with atomic_path(out, inputs=[log.path], where=where) as tmp, \
            SessionWriter(tmp, info or log.info) as w:
        for name, data in log.metadata_records.items():
            if name != METADATA_SESSION:
                w.write_metadata(name, data)
        # Copied messages come before added ones at the same log time.
        for _, kind, item in heapq.merge(copied(), sorted(new(), key=lambda a: a[0]),
                                         key=lambda a: (a[0], a[1])):
            if kind == 1:
                item(w)
            else:
                schema, enc, data, msg_enc = formats[item.topic]
                w.write_copy(item.topic, schema, enc, data, msg_enc, item.log_time_ns, item.data)
    return Path(out)
