"""Salvage the whole chunks of a cut-off or damaged log (the ``recover`` command is
``apps/recover.py``).

The file is read record by record. A chunk whose CRC fails or that does not
decompress is skipped; where a damaged length leaves no record to continue from,
the scan searches forward for the next chunk that checks out. Schemas and channels
come from the chunks and, when the file's end survived, from its summary. What is
recovered is written as a new, indexed log (chunks of about a second, zstd, CRCs).
"""

from __future__ import annotations

import mmap
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mhri_replay.core.files import check_input, open_input
from mhri_replay.core.limits import MAX_LOG_BYTES
from mhri_replay.core.outputs import atomic_path, check_output
from mhri_replay.logs.chunks import (
    CHUNK_HEAD,
    COMPRESSIONS,
    FOOTER,
    FOOTER_BYTES,
    MCAP_MAGIC,
    MESSAGE_HEAD,
    OP_ATTACHMENT,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_METADATA,
    OP_SCHEMA,
    OP_STATISTICS,
    RECORD_HEAD,
    U32,
    U64,
    Damaged,
    iter_records,
    parse_chunk,
    parse_record,
    read_record,
)

EXIT_ALL, EXIT_SOME, EXIT_NONE = 0, 3, 1
CHUNK_SECONDS = 1.0  # as the session writer: a cut loses at most about a second


@dataclass
class RecoveryReport:
    source: str
    output: str | None = None
    bytes_total: int = 0
    chunks_recovered: int = 0
    chunks_skipped: list[str] = field(default_factory=list)  # "byte N: reason"
    unreadable: list[str] = field(default_factory=list)  # byte ranges skipped by resync
    messages: int = 0
    messages_orphaned: int = 0  # their channel's definition was lost
    expected_messages: int | None = None  # from the summary's statistics, when it survived
    metadata: int = 0
    attachments: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    ended: str = ""  # how the scan ended: "footer", "data end", "cut: ..."

    @property
    def complete(self) -> bool:
        return self.ended in ("footer", "data end")

    @property
    def exit_code(self) -> int:
        if self.messages == 0:
            return EXIT_NONE
        lost = (
            not self.complete
            or self.chunks_skipped
            or self.unreadable
            or self.messages_orphaned
            or (self.expected_messages is not None and self.messages < self.expected_messages)
        )
        return EXIT_SOME if lost else EXIT_ALL

    def describe(self) -> str:
        span = ((self.last_ns or 0) - (self.first_ns or 0)) / 1e9
        lines = [
            f"{self.source}: recovered {self.messages} messages ({span:.1f} s) from "
            f"{self.chunks_recovered} chunks, {self.metadata} metadata records; "
            f"the scan ended: {self.ended}"
        ]
        if self.expected_messages is not None:
            lines.append(f"  the summary counts {self.expected_messages} messages")
        lines += [f"  skipped chunk at {c}" for c in self.chunks_skipped]
        lines += [f"  unreadable bytes {u}" for u in self.unreadable]
        if self.messages_orphaned:
            lines.append(
                f"  {self.messages_orphaned} messages lost with their channel's definition"
            )
        verdict = {
            EXIT_ALL: "everything was recovered",
            EXIT_SOME: "some of the log was lost",
            EXIT_NONE: "nothing could be recovered",
        }[self.exit_code]
        lines.append(f"  {verdict}" + (f"; wrote {self.output}" if self.output else ""))
        return "\n".join(lines)


def _plausible(mm: mmap.mmap, pos: int, chunk_only: bool = False) -> bool:
    """Does a record header that fits in the file start at ``pos``?"""
    size = len(mm)
    if pos + RECORD_HEAD > size:
        return False
    op = mm[pos]
    length = U64.unpack_from(mm, pos + 1)[0]
    if not (OP_HEADER <= op <= OP_DATA_END) or length > size - pos - RECORD_HEAD:
        return False
    if op != OP_CHUNK:
        return not chunk_only
    name = pos + RECORD_HEAD + CHUNK_HEAD.size + U32.size  # the chunk's compression name
    if length < CHUNK_HEAD.size + U32.size:
        return False
    clen = U32.unpack_from(mm, name - U32.size)[0]
    return clen <= 8 and bytes(mm[name : name + clen]) in {c.encode() for c in COMPRESSIONS}


def _body(mm: mmap.mmap, pos: int) -> bytes:
    """The body of the record at ``pos`` (its length already checked by _plausible)."""
    return read_record(mm, pos, len(mm))[2]


def _resync(mm: mmap.mmap, start: int) -> int | None:
    """The next offset after ``start`` where a chunk that checks out begins."""
    pos = start
    while (pos := mm.find(bytes([OP_CHUNK]), pos + 1)) != -1:
        if _plausible(mm, pos, chunk_only=True):
            try:
                parse_chunk(_body(mm, pos), pos)
                return pos
            except Damaged:
                continue
    return None


def _summary(mm: mmap.mmap) -> tuple[list[Any], int | None]:
    """(schemas and channels, message count) from the summary, if the file's end survived."""
    from mcap.records import Channel, Schema, Statistics

    size = len(mm)
    foot = size - len(MCAP_MAGIC) - FOOTER_BYTES
    if foot < 0 or mm[size - len(MCAP_MAGIC) :] != MCAP_MAGIC or mm[foot] != OP_FOOTER:
        return [], None
    summary_start = FOOTER.unpack_from(mm, foot)[2]
    records: list[Any] = []
    count = None
    try:
        for pos, op, body in iter_records(
            mm,
            summary_start,
            foot if summary_start else 0,
            frozenset({OP_SCHEMA, OP_CHANNEL, OP_STATISTICS}),
        ):
            if op == OP_SCHEMA:
                records.append(parse_record(Schema, body, pos))
            elif op == OP_CHANNEL:
                records.append(parse_record(Channel, body, pos))
            elif op == OP_STATISTICS:
                count = parse_record(Statistics, body, pos).message_count
    except (Damaged, struct.error):
        return records, None
    return records, count


class _Output:
    """The recovered log: the mcap Writer with schemas and channels re-registered."""

    def __init__(self, path: Path, profile: str, library: str):
        from mcap.writer import CompressionType, Writer

        self.path = path
        self._f = open(path, "wb")  # noqa: SIM115 - closed in finish()
        self._w = Writer(self._f, compression=CompressionType.ZSTD, enable_crcs=True)
        self._w.start(profile=profile, library=library)
        self._schemas: dict[int, int] = {0: 0}
        self._channels: dict[int, int] = {}
        self._pending: dict[int, Any] = {}  # channel id -> Channel whose schema is not seen yet
        self._known_schemas: dict[int, Any] = {}
        self._chunk_start: int | None = None
        self.sequence = 0

    def schema(self, s: Any) -> None:
        if s.id not in self._schemas:
            self._schemas[s.id] = self._w.register_schema(s.name, s.encoding, s.data)
            for cid, ch in list(self._pending.items()):
                if ch.schema_id == s.id:
                    del self._pending[cid]
                    self.channel(ch)

    def channel(self, c: Any) -> None:
        if c.id in self._channels:
            return
        if c.schema_id not in self._schemas:
            self._pending[c.id] = c
            return
        self._channels[c.id] = self._w.register_channel(
            c.topic, c.message_encoding, self._schemas[c.schema_id], dict(c.metadata)
        )

    def message(self, channel_id: int, log_time: int, data: bytes) -> bool:
        if channel_id not in self._channels:
            return False
        if self._chunk_start is None:
            self._chunk_start = log_time
        elif abs(log_time - self._chunk_start) >= CHUNK_SECONDS * 1e9:
            self._w.flush()
            self._chunk_start = log_time
        # Publish time and sequence are not kept by the chunk parser; the session
        # writer sets them to the log time and the message count, as here.
        self._w.add_message(
            self._channels[channel_id],
            log_time=log_time,
            data=data,
            publish_time=log_time,
            sequence=self.sequence,
        )
        self.sequence += 1
        return True

    def metadata(self, name: str, md: dict[str, str]) -> None:
        self._w.add_metadata(name, md)

    def attachment(self, a: Any) -> None:
        self._w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)

    def finish(self) -> None:
        try:
            self._w.finish()
        finally:
            self._f.close()


def recover(src: str | Path, dst: str | Path) -> RecoveryReport:
    """Copy every whole, CRC-checked chunk of ``src`` into a new log at ``dst``
    (through ``mhri_replay.core.outputs``: never onto ``src`` or a device, and nothing is
    left behind when the disk fills)."""

    src, dst = Path(src), Path(dst)
    size = check_input(src, "session log", MAX_LOG_BYTES)  # a regular file, or one line
    check_output(dst, [src], "--out")
    report = RecoveryReport(str(src), bytes_total=size)
    if report.bytes_total == 0:
        report.ended = "cut: the file is empty"
        return report
    with atomic_path(dst, [src], "--out", may_skip=True) as partial:
        _scan(src, partial, report)
        if report.messages == 0:
            partial.unlink(missing_ok=True)  # nothing recovered: no output
            return report
    report.output = str(dst)
    return report


def _start_output(mm: mmap.mmap, partial: Path, report: RecoveryReport) -> tuple[_Output, int]:
    """The new log, with the header's profile and the summary's schemas and channels when
    they survived; the offset of the first record after the magic."""
    from mcap.records import Header, Schema

    pos = len(MCAP_MAGIC) if mm[: len(MCAP_MAGIC)] == MCAP_MAGIC else 0
    header = None
    if _plausible(mm, pos) and mm[pos] == OP_HEADER:
        try:
            header = parse_record(Header, _body(mm, pos), pos)
        except Damaged:
            report.unreadable.append(f"{pos}: the header record is damaged")
    out = _Output(
        partial,
        header.profile if header else "",
        header.library if header else "mhri-replay recover",
    )
    summary_records, report.expected_messages = _summary(mm)
    for rec in summary_records:
        (out.schema if isinstance(rec, Schema) else out.channel)(rec)
    return out, pos


def _take(
    out: _Output, report: RecoveryReport, channel_id: int, log_time: int, data: bytes
) -> None:
    if out.message(channel_id, log_time, data):
        report.messages += 1
        report.first_ns = min(report.first_ns or log_time, log_time)
        report.last_ns = max(report.last_ns or log_time, log_time)
    else:
        report.messages_orphaned += 1


def _copy_record(op: int, body: bytes, pos: int, out: _Output, report: RecoveryReport) -> bool:
    """One record into the new log; True where it ends the data (data end, footer).
    Raises Damaged or struct.error for a record that does not parse."""
    from mcap.records import Attachment, Channel, Metadata, Schema

    if op == OP_CHUNK:
        contents = parse_chunk(body, pos)
        report.chunks_recovered += 1
        for kind, rec in contents.records:
            if kind == OP_SCHEMA:
                out.schema(rec)
            elif kind == OP_CHANNEL:
                out.channel(rec)
            else:
                _take(out, report, *rec)
    elif op == OP_SCHEMA:
        out.schema(parse_record(Schema, body, pos))
    elif op == OP_CHANNEL:
        out.channel(parse_record(Channel, body, pos))
    elif op == OP_MESSAGE:
        channel_id, _seq, log_time, _pub = MESSAGE_HEAD.unpack_from(body, 0)
        _take(out, report, channel_id, log_time, body[MESSAGE_HEAD.size :])
    elif op == OP_METADATA:
        md = parse_record(Metadata, body, pos)
        out.metadata(md.name, dict(md.metadata))
        report.metadata += 1
    elif op == OP_ATTACHMENT:
        out.attachment(parse_record(Attachment, body, pos))
        report.attachments += 1
    elif op in (OP_DATA_END, OP_FOOTER):
        report.ended = "data end" if op == OP_DATA_END else "footer"
        return True
    return False


def _scan(src: Path, partial: Path, report: RecoveryReport) -> None:
    """Read ``src`` record by record into the new log ``partial``, filling ``report``:
    past bytes that hold no record to the next chunk that checks out, past a record
    that does not parse to the next one (or, if its length is damaged, the next chunk)."""
    with (
        open_input(src, "session log", MAX_LOG_BYTES) as f,
        mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm,
    ):
        size = len(mm)
        out, pos = _start_output(mm, partial, report)
        try:
            while True:
                if pos >= size:
                    report.ended = "cut: the file ends without a footer"
                    break
                if not _plausible(mm, pos):
                    nxt = _resync(mm, pos)
                    if nxt is None:
                        report.ended = (
                            f"cut: the file ends inside a record at byte {pos} ({size - pos} bytes)"
                        )
                        break
                    report.unreadable.append(f"{pos}-{nxt}")
                    pos = nxt
                op, body = mm[pos], _body(mm, pos)
                nxt = pos + RECORD_HEAD + len(body)
                try:
                    if _copy_record(op, body, pos, out, report):
                        break
                except (Damaged, struct.error) as e:
                    what = e.what if isinstance(e, Damaged) else f"bad record ({e})"
                    if op == OP_CHUNK:
                        report.chunks_skipped.append(f"byte {pos}: {what}")
                    else:
                        report.unreadable.append(f"{pos}-{nxt} ({what})")
                    if not _plausible(mm, nxt) and nxt < size:
                        resynced = _resync(mm, pos)
                        if resynced is not None:
                            nxt = resynced
                pos = nxt
        finally:
            out.finish()
