"""Writes session logs: a context manager over the mcap library's Writer.

Chunks are closed every ``chunk_seconds`` of log time (or earlier at
``chunk_bytes``), zstd-compressed with CRCs, so a recording cut off at any point
keeps all but its last chunk. The file is always finished, also when the body of
the ``with`` raises: what was recorded is never lost to an exception.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from types import TracebackType
from typing import IO

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawAudio_pb2 import RawAudio
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from mhri_replay.core.constants import (
    CAMERA_TOPICS,
    FACE_TOPICS,
    MCAP_PROFILE,
    METADATA_SESSION,
    SCHEMA_ANNOTATION,
    SCHEMA_CAPTURE_STATS,
    SCHEMA_COMPRESSED_IMAGE,
    SCHEMA_IMAGE_ANNOTATIONS,
    SCHEMA_RAW_AUDIO,
    SCHEMA_UTTERANCE,
    TOPIC_ANNOTATIONS,
    TOPIC_AUDIO,
    TOPIC_CAPTURE_STATS,
    TOPIC_TRANSCRIPT,
)
from mhri_replay.logs.face_format import FaceBox, encode_faces, faces_schema
from mhri_replay.logs.format import (
    ANNOTATION_SCHEMA,
    CAPTURE_STATS_SCHEMA,
    UTTERANCE_SCHEMA,
    Annotation,
    SessionInfo,
    Utterance,
    decode_json,
    schema_bytes,
)


class SessionWriter:
    """Write one session log.

    >>> with SessionWriter("s.mcap", info) as w:       # doctest: +SKIP
    ...     w.write_image("scene", t_ns, jpeg_bytes)
    ...     w.write_utterance(utt)
    ...     w.write_annotation(ann, log_time_ns=utt.end_ns)

    Messages should come in non-decreasing log time (capture time), as a recorder
    produces them; chunks are closed by log time.
    """

    def __init__(
        self,
        output: str | os.PathLike | IO[bytes],
        info: SessionInfo,
        chunk_seconds: float = 1.0,
        chunk_bytes: int = 1 << 20,
    ):
        self._own = not hasattr(output, "write")
        self._stream: IO[bytes] = open(output, "wb") if self._own else output  # type: ignore[arg-type]  # noqa: SIM115
        self._writer = Writer(
            self._stream,
            chunk_size=chunk_bytes,
            compression=CompressionType.ZSTD,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        self._writer.start(profile=MCAP_PROFILE, library=info.tool)
        # Metadata goes first so that a truncated file still describes itself.
        self._writer.add_metadata(METADATA_SESSION, info.to_metadata())
        self._chunk_ns = int(chunk_seconds * 1e9)
        self._chunk_start: int | None = None
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._camera_frames = {name: f"{name}_camera" for name in CAMERA_TOPICS}
        self._closed = False
        self.message_count = 0
        # The required channels go into the first chunk, so that a recording cut off
        # after any whole chunk still has every required topic.
        for topic in CAMERA_TOPICS.values():
            self._channel(topic, SCHEMA_COMPRESSED_IMAGE)
        self._channel(TOPIC_TRANSCRIPT, SCHEMA_UTTERANCE)

    # -- channels -----------------------------------------------------------------
    def _schema(self, name: str) -> int:
        if name not in self._schemas:
            if name == SCHEMA_COMPRESSED_IMAGE:
                enc = "protobuf"
                data = build_file_descriptor_set(CompressedImage).SerializeToString()
            elif name == SCHEMA_RAW_AUDIO:
                enc, data = "protobuf", build_file_descriptor_set(RawAudio).SerializeToString()
            elif name == SCHEMA_IMAGE_ANNOTATIONS:
                enc, data = "protobuf", faces_schema()
            else:
                schema = {
                    SCHEMA_UTTERANCE: UTTERANCE_SCHEMA,
                    SCHEMA_ANNOTATION: ANNOTATION_SCHEMA,
                    SCHEMA_CAPTURE_STATS: CAPTURE_STATS_SCHEMA,
                }[name]
                enc, data = "jsonschema", schema_bytes(schema)
            self._schemas[name] = self._writer.register_schema(name, enc, data)
        return self._schemas[name]

    def _channel(self, topic: str, schema: str) -> int:
        if topic not in self._channels:
            encoding = "json" if schema.startswith("mhri.") else "protobuf"
            self._channels[topic] = self._writer.register_channel(
                topic, encoding, self._schema(schema)
            )
        return self._channels[topic]

    def _add(self, topic: str, schema: str, log_time_ns: int, data: bytes) -> None:
        if self._closed:
            raise ValueError("SessionWriter is finished")
        channel = self._channel(topic, schema)
        if self._chunk_start is None:
            self._chunk_start = log_time_ns
        elif log_time_ns - self._chunk_start >= self._chunk_ns:
            self._writer.flush()  # closes the chunk in progress
            self._chunk_start = log_time_ns
        self._writer.add_message(
            channel,
            log_time=log_time_ns,
            data=data,
            publish_time=log_time_ns,
            sequence=self.message_count,
        )
        self.message_count += 1

    # -- messages -------------------------------------------------------------------
    def write_image(self, camera: str, t_ns: int, jpeg: bytes, fmt: str = "jpeg") -> None:
        """One camera frame; ``camera`` is "scene" or "robot_eye"; ``t_ns`` capture time."""
        if camera not in CAMERA_TOPICS:
            raise ValueError(f"camera {camera!r} is not one of {sorted(CAMERA_TOPICS)}")
        if not jpeg:
            raise ValueError("an image message needs image data")
        msg = CompressedImage(data=jpeg, format=fmt, frame_id=self._camera_frames[camera])
        msg.timestamp.FromNanoseconds(t_ns)
        self._add(CAMERA_TOPICS[camera], SCHEMA_COMPRESSED_IMAGE, t_ns, msg.SerializeToString())

    def write_faces(self, camera: str, t_ns: int, boxes: list[FaceBox]) -> None:
        """The tracked faces of one camera frame (``face_format``), logged at its time."""
        if camera not in FACE_TOPICS:
            raise ValueError(f"camera {camera!r} is not one of {sorted(FACE_TOPICS)}")
        self._add(FACE_TOPICS[camera], SCHEMA_IMAGE_ANNOTATIONS, t_ns, encode_faces(t_ns, boxes))

    def write_audio(self, t_ns: int, pcm_s16: bytes, sample_rate: int, channels: int = 1) -> None:
        """One block of little-endian interleaved 16-bit PCM starting at ``t_ns``."""
        msg = RawAudio(
            data=pcm_s16, format="pcm-s16", sample_rate=sample_rate, number_of_channels=channels
        )
        msg.timestamp.FromNanoseconds(t_ns)
        self._add(TOPIC_AUDIO, SCHEMA_RAW_AUDIO, t_ns, msg.SerializeToString())

    def write_utterance(self, utt: Utterance, log_time_ns: int | None = None) -> None:
        """Logged at the utterance's end by default: that is when a transcript exists."""
        self._add(
            TOPIC_TRANSCRIPT,
            SCHEMA_UTTERANCE,
            utt.end_ns if log_time_ns is None else log_time_ns,
            self._checked(SCHEMA_UTTERANCE, utt.to_json(), utt.id),
        )

    def write_annotation(self, ann: Annotation, log_time_ns: int) -> None:
        """Logged at ``log_time_ns``, by convention its utterance's end."""
        self._add(
            TOPIC_ANNOTATIONS,
            SCHEMA_ANNOTATION,
            log_time_ns,
            self._checked(SCHEMA_ANNOTATION, ann.to_json(), ann.utterance_id),
        )

    @staticmethod
    def _checked(schema: str, data: bytes, utterance_id: str) -> bytes:
        # A message that does not match its schema is refused here, not found by a reader.
        decode_json(schema, data, f"utterance {utterance_id!r}")
        return data

    def write_capture_stats(
        self, t_ns: int, captured: dict[str, int], dropped: dict[str, int], queue_depth: int = 0
    ) -> None:
        data = json.dumps(
            {"frames_captured": captured, "frames_dropped": dropped, "queue_depth": queue_depth}
        ).encode()
        self._add(TOPIC_CAPTURE_STATS, SCHEMA_CAPTURE_STATS, t_ns, data)

    def declare_transcript(self) -> None:
        """Register the transcript topic before any utterance: a live capture's log then
        has every required topic while its transcript is still to come."""
        self._channel(TOPIC_TRANSCRIPT, SCHEMA_UTTERANCE)

    def write_labels(
        self, utterances: Iterable[Utterance], annotations: dict[str, Annotation] | None = None
    ) -> None:
        for u in utterances:
            self.write_utterance(u)
            if annotations and u.id in annotations:
                self.write_annotation(annotations[u.id], u.end_ns)

    def flush(self) -> None:
        """Close the chunk in progress and push it to the file (a checkpoint on disk)."""
        self._writer.flush()

    # -- lifetime ---------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            if self._own:
                self._stream.close()

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
