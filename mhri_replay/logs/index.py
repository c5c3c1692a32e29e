"""What a session log's file holds and where: schemas, channels, chunks, metadata.

``LogIndex`` is the part of ``SessionLog`` that opens the MCAP container. It reads the
footer and summary (checking the summary CRC); when there is no usable summary it
scans the data section record by record, keeps the whole chunks up to the first cut
or damaged record, and says in a ``Recovery`` how much that was. Record reading is
bounded (``log_chunks``), so a damaged file ends in ``LogError`` or ``Damaged``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import IO, Any

from mhri_replay.core.constants import METADATA_SESSION
from mhri_replay.core.errors import LogError
from mhri_replay.logs.chunks import (
    DATA_END_BYTES,
    FOOTER,
    FOOTER_BYTES,
    MCAP_MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    ChunkRef,
    Cut,
    Damaged,
    OffsetBytes,
    check_crc,
    iter_records,
    parse_chunk,
    parse_record,
    read_record_at,
)


@dataclass(frozen=True)
class TopicStats:
    topic: str
    schema: str
    count: int
    first_ns: int | None = None
    last_ns: int | None = None

    @property
    def rate_hz(self) -> float:
        if self.count < 2 or self.first_ns is None or self.last_ns is None:
            return 0.0
        span = (self.last_ns - self.first_ns) / 1e9
        return (self.count - 1) / span if span > 0 else 0.0


@dataclass(frozen=True)
class Recovery:
    """What a record-by-record read of a log without a usable summary got back."""

    bytes_read: int  # up to the end of the last whole chunk
    bytes_total: int
    messages: int
    chunks: int
    reason: str  # why the summary was not used
    complete: bool  # the data section was read to its end (only the summary was missing)

    def describe(self, duration_s: float) -> str:
        pct = 100.0 * self.bytes_read / max(self.bytes_total, 1)
        upto = "its whole data section" if self.complete else "up to the last whole chunk"
        return (
            f"the log has no usable summary ({self.reason}); recovered {self.messages} "
            f"messages ({duration_s:.1f} s) from {self.chunks} chunks, {upto}: "
            f"{self.bytes_read} of {self.bytes_total} bytes ({pct:.0f} %)"
        )


@dataclass(frozen=True)
class _Channel:
    topic: str
    schema: str
    encoding: str


class LogIndex:
    """Schemas, channels, chunks, metadata and per-topic statistics of one MCAP file."""

    path: Any
    where: str
    size: int
    _schemas: dict[int, tuple[str, str]]  # id -> (name, encoding)
    _channels: dict[int, _Channel]
    _metadata: dict[str, dict[str, str]]
    _chunks: list[ChunkRef]
    topics: dict[str, TopicStats]
    start_ns: int
    end_ns: int
    recovery: Recovery | None

    # -- opening: the summary ---------------------------------------------------------------
    def _open_indexed(self, f: IO[bytes]) -> str | None:
        """Read the footer and summary; return why they cannot be used, or None."""
        from mcap.records import Channel, ChunkIndex, MetadataIndex, Schema, Statistics

        footer_at = self.size - len(MCAP_MAGIC) - FOOTER_BYTES
        if footer_at < len(MCAP_MAGIC):
            return "the file is too short to hold a footer"
        f.seek(footer_at)
        tail = f.read(FOOTER_BYTES + len(MCAP_MAGIC))
        if tail[FOOTER_BYTES:] != MCAP_MAGIC:
            return "it does not end with the MCAP magic bytes: the recording was cut off"
        opcode, length, summary_start, _, summary_crc = FOOTER.unpack_from(tail)
        if opcode != OP_FOOTER or length != FOOTER_BYTES - 9:
            return "no footer record before the closing magic bytes"
        if summary_start == 0:
            return "the writer wrote no summary section"
        if not len(MCAP_MAGIC) + DATA_END_BYTES <= summary_start <= footer_at:
            return "the footer points outside the file"
        f.seek(summary_start)
        summary = f.read(footer_at - summary_start)
        try:
            check_crc(summary + tail[: FOOTER.size - 4], summary_crc, "summary", summary_start)
            stats = None
            channels, chunk_indexes, metadata_at = [], [], []
            for offset, op, body in iter_records(
                OffsetBytes(summary, summary_start), summary_start, footer_at
            ):
                if op == OP_SCHEMA:
                    s = parse_record(Schema, body, offset)
                    self._schemas[s.id] = (s.name, s.encoding)
                elif op == OP_CHANNEL:
                    channels.append(parse_record(Channel, body, offset))
                elif op == OP_CHUNK_INDEX:
                    chunk_indexes.append(parse_record(ChunkIndex, body, offset))
                elif op == OP_STATISTICS:
                    stats = parse_record(Statistics, body, offset)
                elif op == OP_METADATA_INDEX:
                    metadata_at.append(parse_record(MetadataIndex, body, offset))
        except Damaged as e:
            return f"the summary is damaged: {e}"
        if stats is None or not chunk_indexes:
            return "the summary has no statistics or no chunk index"
        data_end = summary_start - DATA_END_BYTES
        try:
            for c in channels:
                self._add_channel(c, summary_start)
        except Damaged as e:
            return f"the summary is damaged: {e}"
        for ci in chunk_indexes:
            if not len(MCAP_MAGIC) <= ci.chunk_start_offset <= data_end - ci.chunk_length:
                return "a chunk index points outside the data section"
            if any(cid not in self._channels for cid in ci.message_index_offsets):
                return "a chunk index names a channel the summary does not have"
            self._chunks.append(
                ChunkRef(
                    ci.chunk_start_offset,
                    ci.chunk_length,
                    ci.message_start_time,
                    ci.message_end_time,
                    frozenset(ci.message_index_offsets) or None,
                )
            )
        try:
            for mi in metadata_at:
                if mi.name == METADATA_SESSION and mi.offset + mi.length <= data_end:
                    self._read_metadata(
                        read_record_at(f, mi.offset, mi.offset + mi.length, OP_METADATA), mi.offset
                    )
            if METADATA_SESSION not in self._metadata:
                # No metadata index: walk the data section's record heads for it.
                for offset, _, body in iter_records(
                    f, len(MCAP_MAGIC), data_end, frozenset({OP_METADATA})
                ):
                    if body:
                        self._read_metadata(body, offset)
                    if METADATA_SESSION in self._metadata:
                        break
        except Damaged as e:
            raise LogError(
                f"the session metadata record is damaged: {e.what}",
                f"{self.where}: byte {e.offset}",
            ) from None
        firsts, lasts = self._channel_spans(f, chunk_indexes, data_end)
        counts = stats.channel_message_counts
        self._set_topics(
            {cid: (counts.get(cid, 0), firsts.get(cid), lasts.get(cid)) for cid in self._channels}
        )
        self.start_ns, self.end_ns = stats.message_start_time, stats.message_end_time
        return None

    @staticmethod
    def _channel_spans(
        f: IO[bytes], chunk_indexes: list, data_end: int
    ) -> tuple[dict[int, int], dict[int, int]]:
        """First and last log time of each channel, from the message indexes of the
        first and last chunk that hold it (the chunk's own bounds where one is unreadable)."""
        from mcap.records import MessageIndex

        firsts: dict[int, int] = {}
        lasts: dict[int, int] = {}
        first_ci: dict[int, object] = {}
        last_ci: dict[int, object] = {}
        for ci in sorted(chunk_indexes, key=lambda c: c.message_start_time):
            for cid in ci.message_index_offsets:
                first_ci.setdefault(cid, ci)
                last_ci[cid] = ci
        for picked, out, pick in ((first_ci, firsts, min), (last_ci, lasts, max)):
            for cid, ci in picked.items():
                bound = ci.message_start_time if pick is min else ci.message_end_time
                try:
                    at = ci.message_index_offsets[cid]
                    body = read_record_at(f, at, data_end, OP_MESSAGE_INDEX)
                    times = [t for t, _ in parse_record(MessageIndex, body, at).records]
                    out[cid] = pick(times) if times else bound
                except Damaged:
                    out[cid] = bound
        return firsts, lasts

    def _schema_name(self, schema_id: int) -> str:
        return self._schemas.get(schema_id, ("", ""))[0]

    def _read_metadata(self, body: bytes, offset: int) -> None:
        from mcap.records import Metadata

        md = parse_record(Metadata, body, offset)
        self._metadata.setdefault(md.name, dict(md.metadata))

    def _set_topics(self, per_channel: dict[int, tuple[int, int | None, int | None]]) -> None:
        """TopicStats from (count, first, last) per channel; a topic may span channels."""
        merged: dict[str, tuple[str, int, list[int], list[int]]] = {}
        for cid, (count, first, last) in per_channel.items():
            ch = self._channels[cid]
            _, n, firsts, lasts = merged.setdefault(ch.topic, (ch.schema, 0, [], []))
            firsts.extend([first] if first is not None else [])
            lasts.extend([last] if last is not None else [])
            merged[ch.topic] = (ch.schema, n + count, firsts, lasts)
        self.topics = {
            t: TopicStats(t, schema, n, min(fs, default=None), max(ls, default=None))
            for t, (schema, n, fs, ls) in merged.items()
        }

    # -- opening: a scan, for logs without a usable summary -------------------------------------
    def _open_scan(self, f: IO[bytes], reason: str) -> None:
        """Read the data section record by record up to its end or its first damaged
        record; keep the whole chunks before it."""
        from mcap.records import Channel, Schema

        counts: dict[int, int] = {}
        firsts: dict[int, int] = {}
        lasts: dict[int, int] = {}
        messages, good_end, complete = 0, len(MCAP_MAGIC), False
        try:
            for offset, op, body in iter_records(
                f,
                len(MCAP_MAGIC),
                self.size,
                frozenset({OP_SCHEMA, OP_CHANNEL, OP_CHUNK, OP_METADATA, OP_MESSAGE, OP_DATA_END}),
            ):
                if op == OP_DATA_END:
                    good_end, complete = offset, True
                    break
                if op == OP_CHUNK:
                    contents = parse_chunk(body, offset)
                    for rop, rec in contents.records:
                        if rop == OP_SCHEMA:
                            self._schemas[rec.id] = (rec.name, rec.encoding)
                        elif rop == OP_CHANNEL:
                            self._add_channel(rec, offset)
                        else:
                            cid, t, _ = rec
                            if cid not in self._channels:
                                raise Damaged(
                                    f"message on channel {cid}, which no channel record defines",
                                    offset,
                                )
                            counts[cid] = counts.get(cid, 0) + 1
                            firsts[cid] = min(firsts.get(cid, t), t)
                            lasts[cid] = max(lasts.get(cid, t), t)
                            messages += 1
                    self._chunks.append(
                        ChunkRef(
                            offset,
                            len(body) + 9,
                            contents.start_ns,
                            contents.end_ns,
                            frozenset(r[1][0] for r in contents.records if r[0] == OP_MESSAGE),
                        )
                    )
                elif op == OP_SCHEMA:
                    s = parse_record(Schema, body, offset)
                    self._schemas[s.id] = (s.name, s.encoding)
                elif op == OP_CHANNEL:
                    self._add_channel(parse_record(Channel, body, offset), offset)
                elif op == OP_METADATA:
                    self._read_metadata(body, offset)
                elif op == OP_MESSAGE:
                    raise LogError(
                        "a message record lies outside any chunk",
                        f"{self.where}: byte {offset}",
                        "session logs keep every message in a chunk; see docs/log-format.md",
                    )
                good_end = offset + 9 + len(body)
        except Cut:
            pass
        except Damaged as e:
            if not self._chunks:
                raise LogError(
                    f"no chunk of the log can be read: {e}",
                    self.where,
                    f"the log is damaged from its start ({reason}); nothing can be recovered",
                ) from None
            reason = f"{reason}; then {e}"
        if not self._chunks:
            raise LogError(
                "the log holds no whole chunk",
                self.where,
                "the recording stopped before its first chunk was written "
                f"({reason}); nothing can be recovered",
            )
        self._set_topics(
            {cid: (counts.get(cid, 0), firsts.get(cid), lasts.get(cid)) for cid in self._channels}
        )
        self.start_ns = min(firsts.values(), default=0)
        self.end_ns = max(lasts.values(), default=0)
        self.recovery = Recovery(good_end, self.size, messages, len(self._chunks), reason, complete)

    def _add_channel(self, c: Any, offset: int) -> None:
        if c.schema_id != 0 and c.schema_id not in self._schemas:
            raise Damaged(
                f"channel {c.topic!r} names schema {c.schema_id}, which no schema record defines",
                offset,
            )
        self._channels[c.id] = _Channel(c.topic, self._schema_name(c.schema_id), c.message_encoding)
