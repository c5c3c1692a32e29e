"""A new log from an existing one: every message kept byte for byte, some topics replaced.

``rewrite_log`` copies the log's header, schemas, channels (topic, encoding, metadata),
attachments, metadata records and every message of the topics it keeps (channel, log
time, publish time, sequence number and data all as they were), drops the messages of
the topics it replaces, and merges new messages in by log time. The session metadata
is written anew (``info``). Chunks close every second of log time, zstd with CRCs, as
the session writer makes them, so a cut-off copy keeps all but its last second.

The file is written through ``mhri_replay.core.outputs``: a temporary file in the target's
folder, renamed over the target only when complete and flushed to disk, and never onto
an input unless ``in_place`` says so (then the rename replaces the log in one step,
and a failure or a kill before it leaves the log as it was).
"""

from __future__ import annotations

import heapq
import io
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from mhri_replay.core.constants import (
    MCAP_PROFILE,
    METADATA_SESSION,
    SCHEMA_ANNOTATION,
    SCHEMA_UTTERANCE,
    TOPIC_ANNOTATIONS,
    TOPIC_TRANSCRIPT,
)
from mhri_replay.core.errors import LogError
from mhri_replay.core.files import open_input
from mhri_replay.core.limits import MAX_LOG_BYTES
from mhri_replay.core.outputs import atomic_path, check_output
from mhri_replay.logs.format import (
    ANNOTATION_SCHEMA,
    UTTERANCE_SCHEMA,
    Annotation,
    SessionInfo,
    Utterance,
    decode_json,
    schema_bytes,
)
from mhri_replay.logs.reader import SessionLog

CHUNK_NS = 1_000_000_000  # as SessionWriter: a cut-off file loses at most its last second


@dataclass(frozen=True)
class NewMessage:
    """A message to add: on ``topic`` (registered with ``schema`` named ``schema_name``
    when the log has no such channel), at ``log_time_ns``. ``schema``: one of the
    project's JSON schemas, or the serialized FileDescriptorSet of a protobuf schema
    (``schema_encoding`` "protobuf", ``message_encoding`` "protobuf")."""

    log_time_ns: int
    topic: str
    schema_name: str
    schema: dict | bytes
    data: bytes
    schema_encoding: str = "jsonschema"
    message_encoding: str = "json"


@dataclass(frozen=True)
class RewriteReport:
    path: Path
    copied: int  # messages kept as they were
    dropped: int  # messages of the replaced topics
    added: int


def rewrite_log(
    log: SessionLog,
    out: str | Path,
    replace: Iterable[str],
    added: Iterable[NewMessage],
    info: SessionInfo,
    inputs: Iterable[str | Path] = (),
    in_place: bool = False,
    where: str | None = None,
) -> RewriteReport:
    """Write ``log`` to ``out`` without the messages of the topics in ``replace``, with
    ``added`` merged in by log time (copied messages first at equal times)."""
    from mcap.reader import SeekingReader
    from mcap.writer import CompressionType, Writer

    if log.recovery is not None:
        raise LogError(
            "the log has no usable summary (it was cut off or damaged)",
            log.where,
            f"run `mhri-replay recover {log.path} -o fixed.mcap` and use fixed.mcap",
        )
    replace = set(replace)
    others = list(inputs)
    if not in_place:
        others.append(log.path)
    check_output(out, others, where)
    new = sorted(added, key=lambda m: m.log_time_ns)
    counts = {"copied": 0, "dropped": 0, "added": 0}
    # The log through core.files (a regular file: a path swapped for a FIFO since the log
    # was indexed is one error, not a read that never ends).
    with (
        io.BufferedReader(open_input(log.path, "session log", MAX_LOG_BYTES, LogError)) as src,
        atomic_path(out, others, where) as tmp,
        open(tmp, "wb") as dst,
    ):
        reader = SeekingReader(src, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
        if summary is None:
            raise LogError(
                "the log has no summary",
                log.where,
                f"run `mhri-replay recover {log.path} -o fixed.mcap` first",
            )
        w = Writer(dst, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True)
        w.start(profile=header.profile or MCAP_PROFILE, library=header.library)
        # Metadata first, as the session writer does: a truncated copy still describes itself.
        w.add_metadata(METADATA_SESSION, info.to_metadata())
        for md in reader.iter_metadata():
            if md.name != METADATA_SESSION:
                w.add_metadata(md.name, dict(md.metadata))
        for a in reader.iter_attachments():
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        schema_ids = {
            sid: w.register_schema(s.name, s.encoding, s.data)
            for sid, s in sorted(summary.schemas.items())
        }
        channel_ids: dict[int, int] = {}
        by_topic: dict[str, int] = {}
        for cid, c in sorted(summary.channels.items()):
            channel_ids[cid] = w.register_channel(
                c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), dict(c.metadata)
            )
            by_topic.setdefault(c.topic, channel_ids[cid])
        new_schemas: dict[tuple[str, str], int] = {}
        for m in new:
            if m.topic not in by_topic:
                key = (m.schema_name, m.schema_encoding)
                if key not in new_schemas:
                    new_schemas[key] = w.register_schema(
                        m.schema_name,
                        m.schema_encoding,
                        schema_bytes(m.schema) if isinstance(m.schema, dict) else m.schema,
                    )
                by_topic[m.topic] = w.register_channel(
                    m.topic, m.message_encoding, new_schemas[key]
                )

        def copied() -> Iterator[tuple[int, int, int, int, int, bytes]]:
            for _schema, channel, msg in reader.iter_messages(log_time_order=True):
                if channel.topic in replace:
                    counts["dropped"] += 1
                    continue
                yield (
                    msg.log_time,
                    0,
                    channel_ids[channel.id],
                    msg.publish_time,
                    msg.sequence,
                    msg.data,
                )

        def fresh() -> Iterator[tuple[int, int, int, int, int, bytes]]:
            for k, m in enumerate(new):
                yield m.log_time_ns, 1, by_topic[m.topic], m.log_time_ns, k, m.data

        chunk_start: int | None = None
        for t, kind, cid, publish, seq, data in heapq.merge(
            copied(), fresh(), key=lambda x: (x[0], x[1])
        ):
            if chunk_start is None:
                chunk_start = t
            elif t - chunk_start >= CHUNK_NS:
                w.flush()  # closes the chunk in progress
                chunk_start = t
            w.add_message(cid, log_time=t, data=data, publish_time=publish, sequence=seq)
            counts["copied" if kind == 0 else "added"] += 1
        w.finish()
    return RewriteReport(Path(out), **counts)


def label_messages(
    utterances: Iterable[Utterance], annotations: dict[str, Annotation]
) -> list[NewMessage]:
    """The transcript and annotation messages of a log, each at its utterance's end (as
    the session writer logs them), checked against their schemas."""
    out = []
    for u in utterances:
        out.append(
            NewMessage(
                u.end_ns,
                TOPIC_TRANSCRIPT,
                SCHEMA_UTTERANCE,
                UTTERANCE_SCHEMA,
                _checked(SCHEMA_UTTERANCE, u.to_json(), u.id),
            )
        )
        if u.id in annotations:
            out.append(
                NewMessage(
                    u.end_ns,
                    TOPIC_ANNOTATIONS,
                    SCHEMA_ANNOTATION,
                    ANNOTATION_SCHEMA,
                    _checked(SCHEMA_ANNOTATION, annotations[u.id].to_json(), u.id),
                )
            )
    return out


def _checked(schema: str, data: bytes, utterance_id: str) -> bytes:
    decode_json(schema, data, f"utterance {utterance_id!r}")
    return data
