"""Reads session logs: metadata, messages in time order, per-utterance windows.

``SessionLog(path)`` opens a log, checks that it is one, and reads its summary. A
log without a usable summary (a recording cut off before it was finished) is read
record by record up to its last whole chunk, with a warning that says how much was
recovered. Messages stream chunk by chunk: a session's video is never held whole.

Every way a file can be damaged ends in one ``LogError`` that names the file and the
byte, topic or utterance at fault. Opening the container is ``log_index``; the bounded
record reading is ``log_chunks``.
"""

from __future__ import annotations

import heapq
import io
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import IO

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from google.protobuf.message import DecodeError

from mhri_replay.core.constants import (
    CAMERA_TOPICS,
    FACE_TOPICS,
    LOG_FORMAT_VERSION,
    METADATA_SESSION,
    REQUIRED_TOPICS,
    ROLE_HUMAN,
    SCHEMA_ANNOTATION,
    SCHEMA_COMPRESSED_IMAGE,
    SCHEMA_UTTERANCE,
    TOPIC_ANNOTATIONS,
    TOPIC_SCHEMAS,
    TOPIC_TRANSCRIPT,
)
from mhri_replay.core.errors import LogError, printable
from mhri_replay.core.files import check_input, open_input
from mhri_replay.core.limits import (
    MAX_IMAGE_SIDE,
    MAX_LOG_BYTES,
    MAX_SESSION_S,
    MAX_TIME_NS,
    MAX_UTTERANCES,
    MAX_WINDOW_MESSAGES,
)
from mhri_replay.core.vocabulary import GAZE_NONE
from mhri_replay.logs.chunks import (
    MCAP_MAGIC,
    OP_CHANNEL,
    OP_CHUNK,
    OP_MESSAGE,
    ChunkRef,
    Damaged,
    Unsupported,
    parse_chunk,
    read_record_at,
)
from mhri_replay.logs.face_format import FaceBox, decode_faces
from mhri_replay.logs.format import Annotation, SessionInfo, Utterance, decode_json
from mhri_replay.logs.index import LogIndex, Recovery, TopicStats

TOPIC_OF_CAMERA = CAMERA_TOPICS
CAMERA_OF_TOPIC = {v: k for k, v in CAMERA_TOPICS.items()}
# Utterances may extend this far past the first/last video frame (one frame period
# and the ASR's end-pointing slack) before they count as outside the recording.
RECORDING_SLACK_NS = 1_000_000_000


@dataclass(frozen=True)
class LogMessage:
    topic: str
    schema: str
    log_time_ns: int
    data: bytes


@dataclass(frozen=True)
class Frame:
    camera: str  # "scene" | "robot_eye"
    t_ns: int  # capture time
    data: bytes  # compressed image, as logged
    format: str = "jpeg"


@dataclass
class UtteranceWindow:
    """One utterance with the frames of both cameras between its start and end, and the
    tracked faces of those frames where the log has them (camera -> frame time -> faces)."""

    index: int
    utterance: Utterance
    annotation: Annotation | None
    frames: dict[str, list[Frame]] = field(default_factory=dict)
    faces: dict[str, dict[int, list[FaceBox]]] = field(default_factory=dict)


def decode_frame(msg: LogMessage, where: str | Callable[[], str]) -> Frame:
    """The image of one camera message; ``where`` (or its callable, only called on an
    error, so that the hot path formats nothing) names the message in errors."""
    img = CompressedImage()
    try:
        img.ParseFromString(msg.data)
        ok = bool(img.data)
    except (DecodeError, RuntimeError, ValueError) as e:
        raise LogError(
            f"message does not match {SCHEMA_COMPRESSED_IMAGE} ({e})",
            where if isinstance(where, str) else where(),
            "the log is damaged or was written by another tool",
        ) from None
    if not ok:
        raise LogError(
            f"{SCHEMA_COMPRESSED_IMAGE} message holds no image data",
            where if isinstance(where, str) else where(),
            "see docs/log-format.md, 'Cameras'",
        )
    check_image(img.data, where)
    return Frame(
        CAMERA_OF_TOPIC.get(msg.topic, msg.topic), msg.log_time_ns, img.data, img.format or "jpeg"
    )


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's frame header (SOFn), or None when the bytes are not
    a JPEG whose markers lead to one. Markers only: a few microseconds, no decoding."""
    n, pos = len(data), 2
    if data[:2] != b"\xff\xd8":
        return None
    while pos + 4 <= n:
        if data[pos] != 0xFF:
            return None
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # markers without a length
            pos += 2
            continue
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if pos + 9 > n:
                return None
            return (
                int.from_bytes(data[pos + 7 : pos + 9], "big"),
                int.from_bytes(data[pos + 5 : pos + 7], "big"),
            )
        length = int.from_bytes(data[pos + 2 : pos + 4], "big")
        if length < 2:
            return None
        pos += 2 + length
    return None


def image_size(data: bytes) -> tuple[int, int] | None:
    """The size an image's header states: JPEG by its markers, anything else through
    Pillow (which reads the header only); None when it is no image either knows."""
    size = jpeg_size(data)
    if size is not None or data[:2] == b"\xff\xd8":
        return size
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(BytesIO(data)) as im:
            return im.size
    except Image.DecompressionBombError:
        return MAX_IMAGE_SIDE + 1, MAX_IMAGE_SIDE + 1  # far more pixels than allowed
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
        return None


BAG_HINT = (
    "`mhri-replay info` on it prints the `record import --bag` line that makes a "
    "session log of it (docs/import.md, 'ROS bags')"
)


def mcap_profile(path: Path) -> str | None:
    """The profile of an MCAP file's Header record (``mhri`` for a session log, ``ros2``
    or ``ros1`` for a ROS bag), None when it has none: the 8-byte magic, opcode 1, a
    uint64 length, then the profile as a uint32-length string (at most 64 bytes read)."""
    try:
        with path.open("rb") as f:
            head = f.read(8 + 1 + 8 + 4 + 64)
    except OSError:
        return None
    if head[:8] != MCAP_MAGIC or len(head) < 21 or head[8] != 1:
        return None
    n = int.from_bytes(head[17:21], "little")
    return head[21 : 21 + n].decode("utf-8", "replace") if n <= 64 else None


def check_image(data: bytes, where: str | Callable[[], str]) -> None:
    """Read an image's header (not its pixels) and refuse one that no decoder could
    read or whose stated size is past ``MAX_IMAGE_SIDE``, before anything decodes it."""
    size = image_size(data)
    if size is None:
        raise LogError(
            "the frame is not an image that can be decoded (no JPEG frame header, "
            "no format Pillow knows)",
            where if isinstance(where, str) else where(),
            "the log is damaged or was written by another tool",
        )
    w, h = size
    if not (0 < w <= MAX_IMAGE_SIDE and 0 < h <= MAX_IMAGE_SIDE):
        raise LogError(
            f"the frame's header claims {w}x{h} pixels, over the limit of {MAX_IMAGE_SIDE} a side",
            where if isinstance(where, str) else where(),
            "see docs/log-format.md, 'Limits'",
        )


class SessionLog(LogIndex):
    """An open session log. Cheap to construct: reads the header and summary only
    (or, for a log without a usable summary, scans its chunks once)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.where = str(self.path)
        self.warnings: list[str] = []
        self.recovery: Recovery | None = None
        if self.path.is_dir():
            raise LogError(
                "is a folder, not a session log", self.where, "give the .mcap files inside it"
            )
        self.size = check_input(self.path, "session log", MAX_LOG_BYTES, LogError)
        if self.size == 0:
            raise LogError(
                "the file is empty", self.where, "the recording was never written; nothing to read"
            )
        self._schemas, self._channels, self._metadata, self._chunks = {}, {}, {}, []
        self.topics = {}
        self.start_ns = self.end_ns = 0
        try:
            with self._open() as f:
                if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                    if self.path.suffix in (".bag", ".db3"):
                        raise LogError("a ROS bag, not a session log", self.where, BAG_HINT)
                    raise LogError(
                        "not an MCAP file (it does not start with the MCAP magic bytes)",
                        self.where,
                        "give a session log written by mhri-replay (.mcap)",
                    )
                reason = self._open_indexed(f)
                if reason is not None:
                    self._schemas, self._channels, self._chunks = {}, {}, []
                    self._open_scan(f, reason)
        except OSError as e:
            raise LogError(f"cannot read the file ({e.strerror})", self.where) from None
        md = self._metadata.get(METADATA_SESSION)
        if md is None:
            if mcap_profile(self.path) in ("ros1", "ros2"):
                raise LogError("a ROS bag, not a session log", self.where, BAG_HINT)
            raise LogError(
                f"no '{METADATA_SESSION}' metadata record",
                self.where,
                "the file is MCAP but not a session log; see docs/log-format.md",
            )
        self.info = SessionInfo.from_metadata(md, f"{self.where}: metadata {METADATA_SESSION}")
        self._check_topics()
        self._check_times()
        if self.info.format_version != LOG_FORMAT_VERSION:
            self.warnings.append(
                f"written in log format version {self.info.format_version}; "
                f"this reader knows {LOG_FORMAT_VERSION}: newer fields are "
                "ignored"
            )
        if self.recovery is not None:
            self.warnings.append(self.recovery.describe(self.duration_s))
        self._labels: tuple[list[Utterance], dict[str, Annotation]] | None = None

    def _open(self) -> IO[bytes]:
        """The log opened for reading through ``core.files`` (a regular file, buffered)."""
        return io.BufferedReader(open_input(self.path, "session log", MAX_LOG_BYTES, LogError))

    def _check_times(self) -> None:
        """Log times past int64 (which numpy and Rerun use) or spanning more than a session
        may last are one error here, not an overflow or a huge timeline later."""
        if self.end_ns > MAX_TIME_NS or self.start_ns > self.end_ns:
            raise LogError(
                f"message log times reach {self.end_ns} ns, past the latest time a "
                f"log may hold ({MAX_TIME_NS} ns, the year 2262)",
                self.where,
                "a clock or the file is wrong; see docs/log-format.md, 'Limits'",
            )
        if self.end_ns - self.start_ns > MAX_SESSION_S * 1e9:
            raise LogError(
                f"the messages span {(self.end_ns - self.start_ns) / 1e9:.0f} s, more "
                f"than the {MAX_SESSION_S} s a session may last",
                self.where,
                "a message time is wrong; see docs/log-format.md, 'Limits'",
            )

    def _check_topics(self) -> None:
        by_topic = {ch.topic: ch for ch in self._channels.values()}
        for topic in REQUIRED_TOPICS:
            if topic not in by_topic:
                raise LogError(
                    f"required topic {topic} is missing",
                    self.where,
                    "a session log needs both cameras and a transcript; see docs/log-format.md",
                )
        for topic, ch in by_topic.items():
            expected = TOPIC_SCHEMAS.get(topic)
            if expected is not None and (ch.schema, ch.encoding) != expected:
                raise LogError(
                    f"topic {topic} has schema '{ch.schema}' with encoding "
                    f"'{ch.encoding}', expected '{expected[0]}' with '{expected[1]}'",
                    self.where,
                    "see docs/log-format.md, 'Topics'",
                )
        # Faces messages counted before any is decoded (the index's counts, or the scan's):
        # a faces message belongs to a frame, so a camera's may outnumber its frames by at
        # most one window's worth (a 10 MB log of 100,000 was decoded for 79 s and 1.1 GB
        # before the window's bound refused it).
        for camera, topic in FACE_TOPICS.items():
            faces = self.topics.get(topic)
            frames = self.topics.get(TOPIC_OF_CAMERA[camera])
            n_frames = frames.count if frames is not None else 0
            if faces is not None and faces.count > n_frames + MAX_WINDOW_MESSAGES:
                raise LogError(
                    f"topic {topic} holds {faces.count:,} faces messages for "
                    f"{n_frames:,} camera frames (one a frame, and at most "
                    f"{MAX_WINDOW_MESSAGES:,} camera frames and faces messages "
                    "more)",
                    self.where,
                    "the log is damaged or crafted; see docs/untrusted-input.md",
                )

    # -- properties ------------------------------------------------------------------------
    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) / 1e9

    @property
    def truncated(self) -> bool:
        """True when the log was not read in full: a recording cut off or damaged."""
        return self.recovery is not None and not self.recovery.complete

    def rel_s(self, t_ns: int) -> float:
        """Seconds since the session's first message."""
        return (t_ns - self.start_ns) / 1e9

    def where_at(self, topic: str, t_ns: int) -> str:
        return f"{self.where}: topic {topic} at {self.rel_s(t_ns):.3f} s"

    # -- messages --------------------------------------------------------------------------
    def messages(self, topics: Iterable[str] | None = None) -> Iterator[LogMessage]:
        """Raw messages of ``topics`` (all when None) in log-time order, streaming.

        Chunks are read in order of their first message; a message is yielded once no
        chunk still unread can hold an earlier one, so only overlapping chunks are held.
        Equal log times keep their order in the file."""
        wanted = None if topics is None else set(topics)
        ids = {cid for cid, ch in self._channels.items() if wanted is None or ch.topic in wanted}
        chunks = sorted(
            (c for c in self._chunks if c.channel_ids is None or c.channel_ids & ids),
            key=lambda c: (c.start_ns, c.offset),
        )
        heap: list[tuple[int, int, int, bytes]] = []
        seq = 0
        with self._open() as f:
            for chunk in chunks:
                while heap and heap[0][0] < chunk.start_ns:
                    yield self._message(heapq.heappop(heap))
                for cid, t, data in self._read_chunk(f, chunk):
                    if cid in ids:
                        heapq.heappush(heap, (t, seq, cid, data))
                        seq += 1
            while heap:
                yield self._message(heapq.heappop(heap))

    def _message(self, item: tuple[int, int, int, bytes]) -> LogMessage:
        t, _, cid, data = item
        ch = self._channels[cid]
        return LogMessage(ch.topic, ch.schema, t, data)

    def _read_chunk(self, f: IO[bytes], chunk: ChunkRef) -> list[tuple[int, int, bytes]]:
        from mcap.records import Channel

        try:
            body = read_record_at(f, chunk.offset, chunk.offset + chunk.length, OP_CHUNK)
            out = []
            for op, rec in parse_chunk(body, chunk.offset).records:
                if op == OP_MESSAGE:
                    if rec[0] not in self._channels:
                        raise Damaged(
                            f"message on channel {rec[0]}, which no channel record defines",
                            chunk.offset,
                        )
                    if rec[1] > MAX_TIME_NS:
                        raise Damaged(
                            f"message log time {rec[1]} ns is past the latest a log "
                            f"may hold ({MAX_TIME_NS})",
                            chunk.offset,
                        )
                    out.append(rec)
                elif op == OP_CHANNEL and isinstance(rec, Channel) and rec.id not in self._channels:
                    self._add_channel(rec, chunk.offset)
            return out
        except Unsupported as e:
            raise LogError(
                e.what,
                f"{self.where}: chunk at byte {e.offset}",
                "rewrite the log with zstd or lz4 chunks (e.g. `mcap convert`)",
            ) from None
        except Damaged as e:
            raise LogError(
                f"the log is damaged: {e.what}",
                f"{self.where}: chunk at byte {e.offset}",
                "run `mhri-replay recover` on it to salvage its whole chunks",
            ) from None

    def frames(self, cameras: Iterable[str] = tuple(CAMERA_TOPICS)) -> Iterator[Frame]:
        for msg in self.messages(TOPIC_OF_CAMERA[c] for c in cameras):
            yield decode_frame(msg, lambda m=msg: self.where_at(m.topic, m.log_time_ns))

    @property
    def face_cameras(self) -> list[str]:
        """The cameras whose face tracks the log holds."""
        return [c for c, t in FACE_TOPICS.items() if t in self.topics]

    def faces(
        self, cameras: Iterable[str] | None = None
    ) -> Iterator[tuple[str, int, list[FaceBox]]]:
        """(camera, frame time, tracked faces) of each frame with a faces message, in time
        order; ``cameras``: those to read (default: all that have face tracks)."""
        topics = {FACE_TOPICS[c]: c for c in (self.face_cameras if cameras is None else cameras)}
        for msg in self.messages(topics):
            yield (
                topics[msg.topic],
                msg.log_time_ns,
                decode_faces(msg.data, self.where_at(msg.topic, msg.log_time_ns)),
            )

    # -- labels ----------------------------------------------------------------------------
    def labels(self) -> tuple[list[Utterance], dict[str, Annotation]]:
        """The transcript (sorted by start) and the annotations by utterance id, checked
        against the participants and the recording's time span."""
        if self._labels is None:
            self._labels = self._read_labels()
        return self._labels

    @property
    def utterances(self) -> list[Utterance]:
        return self.labels()[0]

    @property
    def annotations(self) -> dict[str, Annotation]:
        return self.labels()[1]

    @property
    def has_annotations(self) -> bool:
        return bool(self.labels()[1])

    def _read_labels(self) -> tuple[list[Utterance], dict[str, Annotation]]:
        utts: list[Utterance] = []
        anns: dict[str, Annotation] = {}
        logged_at: dict[str, int] = {}
        for msg in self.messages([TOPIC_TRANSCRIPT, TOPIC_ANNOTATIONS]):
            where = self.where_at(msg.topic, msg.log_time_ns)
            if msg.topic == TOPIC_TRANSCRIPT:
                if msg.schema != SCHEMA_UTTERANCE:
                    raise LogError(
                        f"topic has schema '{msg.schema}', expected {SCHEMA_UTTERANCE}", where
                    )
                utts.append(Utterance.from_dict(decode_json(SCHEMA_UTTERANCE, msg.data, where)))
                if len(utts) > MAX_UTTERANCES:
                    raise LogError(
                        f"the transcript holds more than {MAX_UTTERANCES} utterances",
                        where,
                        "split the session; see docs/log-format.md, 'Limits'",
                    )
            else:
                if msg.schema != SCHEMA_ANNOTATION:
                    raise LogError(
                        f"topic has schema '{msg.schema}', expected {SCHEMA_ANNOTATION}", where
                    )
                a = Annotation.from_dict(decode_json(SCHEMA_ANNOTATION, msg.data, where))
                if a.utterance_id in anns:
                    raise LogError(f"utterance '{a.utterance_id}' is annotated twice", where)
                anns[a.utterance_id] = a
                logged_at[a.utterance_id] = msg.log_time_ns
        utts.sort(key=lambda u: (u.start_ns, u.end_ns))
        self._check_labels(utts, anns, logged_at)
        return utts, anns

    def _check_labels(
        self, utts: list[Utterance], anns: dict[str, Annotation], logged_at: dict[str, int]
    ) -> None:
        ids = set(self.info.participant_ids)
        humans = {p.id for p in self.info.participants if p.role == ROLE_HUMAN}
        seen: set[str] = set()
        video = [self.topics[t] for t in CAMERA_TOPICS.values() if t in self.topics]
        lo = min((s.first_ns for s in video if s.first_ns is not None), default=self.start_ns)
        hi = max((s.last_ns for s in video if s.last_ns is not None), default=self.end_ns)
        for u in utts:
            where = f"{self.where}: {TOPIC_TRANSCRIPT} utterance '{u.id}'"
            if u.id in seen:
                raise LogError("utterance id is used twice", where)
            seen.add(u.id)
            if u.end_ns < u.start_ns:
                raise LogError(
                    f"utterance ends ({self.rel_s(u.end_ns):.3f} s) before it starts "
                    f"({self.rel_s(u.start_ns):.3f} s)",
                    where,
                )
            if u.speaker is not None and u.speaker not in ids:
                raise LogError(
                    f"speaker '{u.speaker}' is not a participant "
                    f"(participants: {', '.join(sorted(ids))})",
                    where,
                )
            if u.start_ns < lo - RECORDING_SLACK_NS or u.end_ns > hi + RECORDING_SLACK_NS:
                raise LogError(
                    f"utterance ({self.rel_s(u.start_ns):.2f}-{self.rel_s(u.end_ns):.2f} s) lies "
                    f"outside the recording's video ({self.rel_s(lo):.2f}-{self.rel_s(hi):.2f} s)",
                    where,
                    "check the transcript's time offset",
                )
        for a in anns.values():
            where = f"{self.where}: {TOPIC_ANNOTATIONS} utterance '{a.utterance_id}'"
            if a.utterance_id not in seen:
                raise LogError("annotation names an utterance the transcript does not have", where)
            t = logged_at[a.utterance_id]
            if not lo - RECORDING_SLACK_NS <= t <= hi + RECORDING_SLACK_NS:
                raise LogError(
                    f"annotation is logged at {self.rel_s(t):.2f} s, outside the recording's "
                    f"video ({self.rel_s(lo):.2f}-{self.rel_s(hi):.2f} s)",
                    where,
                    "log each annotation at its utterance's end",
                )
            named = (
                [("speaker", a.speaker)]
                + [("listener", p) for p in a.listeners]
                + [("respond_to", p) for p in a.respond_to]
            )
            if a.gaze_target != GAZE_NONE:
                named.append(("gaze_target", a.gaze_target))
            for role, pid in named:
                if pid not in ids:
                    raise LogError(
                        f"{role} '{pid}' is not a participant "
                        f"(participants: {', '.join(sorted(ids))})",
                        where,
                    )
            for pid in a.respond_to:
                if pid not in humans:
                    raise LogError(f"respond_to '{pid}' is not a human participant", where)
            if a.respond != bool(a.respond_to):
                raise LogError(
                    "respond and respond_to disagree (respond_to must be non-empty "
                    "exactly when respond is true)",
                    where,
                )

    # -- windows ---------------------------------------------------------------------------
    def windows(self, cameras: Iterable[str] = tuple(CAMERA_TOPICS)) -> Iterator[UtteranceWindow]:
        """Per-utterance windows in utterance order, streaming: each is yielded as soon as
        the video has passed its end, so only the frames of open utterances are held."""
        utts, anns = self.labels()
        cameras = tuple(cameras)
        pending: deque[UtteranceWindow] = deque()
        nxt = 0

        def open_until(t_ns: int) -> None:
            nonlocal nxt
            while nxt < len(utts) and utts[nxt].start_ns <= t_ns:
                u = utts[nxt]
                pending.append(UtteranceWindow(nxt, u, anns.get(u.id), {c: [] for c in cameras}))
                nxt += 1

        face_of = {FACE_TOPICS[c]: c for c in cameras if FACE_TOPICS[c] in self.topics}
        held: dict[int, int] = {}  # messages each open window holds (MAX_WINDOW_MESSAGES)

        def hold(w: UtteranceWindow, topic: str, t_ns: int) -> None:
            held[w.index] = n = held.get(w.index, 0) + 1
            if n > MAX_WINDOW_MESSAGES:
                raise LogError(
                    f"utterance '{printable(w.utterance.id, 80)}' spans more than "
                    f"{MAX_WINDOW_MESSAGES:,} camera frames and faces messages",
                    self.where_at(topic, t_ns),
                    "the log is damaged or crafted; see docs/untrusted-input.md",
                )

        for msg in self.messages([*(TOPIC_OF_CAMERA[c] for c in cameras), *face_of]):
            if msg.topic in face_of:  # logged after its frame, so the window is open
                t, boxes = msg.log_time_ns, None
                for w in pending:
                    if w.utterance.start_ns <= t <= w.utterance.end_ns:
                        hold(w, msg.topic, t)
                        if boxes is None:
                            boxes = decode_faces(msg.data, self.where_at(msg.topic, t))
                        w.faces.setdefault(face_of[msg.topic], {})[t] = boxes
                continue
            frame = decode_frame(msg, lambda m=msg: self.where_at(m.topic, m.log_time_ns))
            open_until(frame.t_ns)
            while pending and pending[0].utterance.end_ns < frame.t_ns:
                held.pop(pending[0].index, None)
                yield pending.popleft()
            for w in pending:
                if w.utterance.start_ns <= frame.t_ns <= w.utterance.end_ns:
                    hold(w, msg.topic, frame.t_ns)
                    w.frames[frame.camera].append(frame)
        open_until(max((u.end_ns for u in utts), default=0))
        yield from pending

    def __repr__(self) -> str:
        return f"SessionLog({self.where!r}, {len(self.topics)} topics, {self.duration_s:.1f} s)"


def find_logs(paths: Iterable[str | Path]) -> list[Path]:
    """Expand folders into the .mcap files they hold (sorted); keep files as given."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(p.glob("*.mcap"))
            if not found:
                raise LogError("folder holds no .mcap files", str(p))
            out.extend(found)
        else:
            out.append(p)
    return out


__all__ = [
    "Frame",
    "LogMessage",
    "Recovery",
    "SessionLog",
    "TopicStats",
    "UtteranceWindow",
    "decode_frame",
    "find_logs",
]
