"""A ROS bag's files, opened with ``rosbags`` and bounded (``formats.bag`` maps them).

``storage_files`` checks every file a bag reads (a regular file, its size, and every
chunk's stated uncompressed size: ``check_mcap_chunks``, ``check_ros1_chunks``) before
rosbags opens one; ``BagReader`` reads the messages of some topics in time order, every
error of rosbags (a cut-off file, a damaged index, a definition that does not parse)
one ``InputError`` line; ``read_topics`` is the index: the topics, their types and
counts, the bag's span. A bag that stores no definitions (ROS 2 SQLite3 before Iron)
is read with ROS 2's standard types and ``EXTRA_MSGS``.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mhri_replay.core.errors import InputError
from mhri_replay.core.files import check_input
from mhri_replay.core.limits import (
    MAX_MEDIA_BYTES,
)

_BAG_SUFFIXES = (".bag", ".mcap", ".db3")


# The ROS4HRI and audio_common definitions, for a bag that stores no definitions (a
# ROS 2 SQLite3 bag before Iron): fields as in ros4hri/hri_msgs (BSD) and
# ros-drivers/audio_common (BSD).
EXTRA_MSGS = {
    "hri_msgs/msg/LiveSpeech": "std_msgs/Header header\nstring incremental\nstring final\n"
    "float64 confidence\nstring language\n",
    "hri_msgs/msg/NormalizedRegionOfInterest2D": "std_msgs/Header header\nfloat32 xmin\n"
    "float32 ymin\nfloat32 xmax\nfloat32 ymax\n"
    "float32 c\n",
    "audio_common_msgs/msg/AudioData": "uint8[] data\n",
    "audio_common_msgs/msg/AudioDataStamped": "std_msgs/Header header\n"
    "audio_common_msgs/AudioData audio\n",
    "audio_common_msgs/msg/AudioInfo": "uint8 channels\nuint32 sample_rate\n"
    "string sample_format\nuint32 bitrate\n"
    "string coding_format\n",
}


def ros_type(msgtype: str) -> str:
    """``sensor_msgs/msg/Image`` (ROS 2) and ``sensor_msgs/Image`` (ROS 1) -> the latter."""
    return msgtype.replace("/msg/", "/")


def is_bag(path: str | Path) -> bool:
    """A rosbag2 folder, a ``.bag`` or ``.db3`` file, or an MCAP file whose profile is
    ``ros1`` or ``ros2`` (a session log's is ``mhri``): read from its header only."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    if p.suffix in (".bag", ".db3"):
        return True
    if p.suffix != ".mcap" or not p.is_file():
        return False
    from mhri_replay.logs.reader import mcap_profile

    return mcap_profile(p) in ("ros1", "ros2")


def storage_files(path: Path) -> list[Path]:
    """The files a bag reads, each checked (a regular file, at most MAX_MEDIA_BYTES)
    before rosbags opens any: a folder's are the ones its metadata names."""
    if not path.exists():
        raise InputError(
            "no such bag", str(path), "give a rosbag2 folder, a .mcap, a .db3 or a ROS 1 .bag"
        )
    if not path.is_dir():
        if path.suffix not in _BAG_SUFFIXES:
            raise InputError(
                f"'{path.suffix}' is not a bag's suffix",
                str(path),
                "give a rosbag2 folder (with metadata.yaml), a .mcap, a .db3 or a ROS 1 .bag",
            )
        check_input(path, "bag", MAX_MEDIA_BYTES)
        if path.suffix == ".mcap":
            check_mcap_chunks(path)
        elif path.suffix == ".bag":
            check_ros1_chunks(path)
        return [path]
    meta = path / "metadata.yaml"
    if not meta.is_file():
        raise InputError(
            "the folder has no metadata.yaml",
            str(path),
            "give the folder `ros2 bag record` wrote, or one of its .mcap / .db3 files",
        )
    from ruamel.yaml import YAML, YAMLError

    from mhri_replay.core.files import read_input
    from mhri_replay.core.limits import MAX_INPUT_FILE_BYTES

    text = read_input(meta, "bag metadata", MAX_INPUT_FILE_BYTES)
    try:
        doc = YAML(typ="safe").load(text)
        names = doc["rosbag2_bagfile_information"]["relative_file_paths"]
        files = [path / Path(str(n)).name for n in names]
    except (YAMLError, KeyError, TypeError, ValueError) as e:
        raise InputError(
            f"the metadata does not parse as rosbag2's ({type(e).__name__})",
            str(meta),
            "rewrite it with `ros2 bag reindex`",
        ) from None
    missing = [f.name for f in files if not f.is_file()]
    if missing:
        raise InputError(
            f"the metadata names files that are not there: {', '.join(missing)}",
            str(meta),
            "copy the whole bag folder, or run `ros2 bag reindex` on what is left",
        )
    for f in files:
        check_input(f, "bag file", MAX_MEDIA_BYTES)
        if f.suffix == ".mcap":
            check_mcap_chunks(f)
    return files


def check_mcap_chunks(path: Path) -> None:
    """Every chunk an MCAP bag file holds claims at most ``MAX_CHUNK_BYTES`` uncompressed,
    before rosbags decompresses one: the records' headers are walked, seeking past their
    bodies (a read of 37 bytes a chunk)."""
    from mhri_replay.logs.chunks import (
        CHUNK_HEAD,
        MAX_CHUNK_BYTES,
        OP_CHUNK,
        OP_DATA_END,
        OP_FOOTER,
        RECORD_HEAD,
        U64,
    )

    with path.open("rb") as f:
        end = f.seek(0, 2)
        pos = 8  # the magic
        while pos + RECORD_HEAD <= end:
            f.seek(pos)
            head = f.read(RECORD_HEAD)
            opcode, length = head[0], U64.unpack_from(head, 1)[0]
            if opcode in (OP_DATA_END, OP_FOOTER):
                return
            if opcode == OP_CHUNK and length >= CHUNK_HEAD.size:
                size = CHUNK_HEAD.unpack(f.read(CHUNK_HEAD.size))[2]
                if size > MAX_CHUNK_BYTES:
                    raise InputError(
                        f"a chunk at byte {pos} claims {size:,} bytes "
                        f"uncompressed, over the {MAX_CHUNK_BYTES:,} byte limit",
                        str(path),
                        "the file is damaged, or written with chunks "
                        "larger than a reader holds: rewrite it with `ros2 bag "
                        "convert`",
                    )
            pos += RECORD_HEAD + length


def check_ros1_chunks(path: Path) -> None:
    """Every chunk of a ROS 1 bag claims at most ``MAX_CHUNK_BYTES`` uncompressed (its
    header's ``size``), before rosbags decompresses one: the records' headers are read,
    their data skipped. A record is a header (a uint32 length, then ``name=value`` fields
    each with a uint32 length) and its data (a uint32 length, the bytes)."""
    from mhri_replay.logs.chunks import MAX_CHUNK_BYTES

    with path.open("rb") as f:
        end = f.seek(0, 2)
        pos = f.seek(13)  # "#ROSBAG V2.0\n"
        while pos + 8 <= end:
            n = int.from_bytes(f.read(4), "little")
            if n > min(end - pos, 1 << 20):
                return  # damaged: rosbags' own check says so
            header = f.read(n)
            fields, k = {}, 0
            while k + 4 <= len(header):
                m = int.from_bytes(header[k : k + 4], "little")
                name, _, value = header[k + 4 : k + 4 + m].partition(b"=")
                fields[name] = value
                k += 4 + m
            if fields.get(b"op") == b"\x05" and len(fields.get(b"size", b"")) == 4:
                size = int.from_bytes(fields[b"size"], "little")
                if size > MAX_CHUNK_BYTES:
                    raise InputError(
                        f"a chunk at byte {pos} claims {size:,} bytes "
                        f"uncompressed, over the {MAX_CHUNK_BYTES:,} byte limit",
                        str(path),
                        "the file is damaged: `rosbag check` and `rosbag reindex` tell and mend",
                    )
            data = int.from_bytes(f.read(4), "little")
            pos = f.seek(pos + 4 + n + 4 + data)


def _reader_errors() -> tuple[type[BaseException], ...]:
    """What rosbags (and what it reads with) raises on a damaged or foreign bag."""
    import struct

    import apsw
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    return (
        AnyReaderError,
        Reader1Error,
        Reader2Error,
        SerdeError,
        TypesysError,
        apsw.Error,
        struct.error,
        EOFError,
        UnicodeDecodeError,
        ValueError,
        KeyError,
        IndexError,
        AssertionError,
        OSError,
    )


class BagReader:
    """``rosbags`` AnyReaders over a bag's storage files, their errors one InputError line.

    A rosbag2 folder's files are each read as a bag of their own (their own index and
    definitions) and merged by time: rosbags' folder reader matches a file's topics to
    those of metadata.yaml by their QoS too, and yields nothing where the two disagree
    (ros2/rosbag2's own talker recording does). A folder of compressed files goes
    through the folder reader, which decompresses them."""

    def __init__(self, path: Path, files: list[Path] | None = None):
        from rosbags.highlevel import AnyReader

        self.path = path
        self.errors = _reader_errors()
        files = files if files is not None else storage_files(path)
        parts = files if all(f.suffix in (".mcap", ".db3", ".bag") for f in files) else [path]
        self.readers: list[Any] = []
        try:
            for part in parts:
                reader = AnyReader([part], default_typestore=_typestore())
                reader.open()
                self.readers.append(reader)
        except self.errors as e:
            self.close()
            raise self.error(e) from None

    def error(self, e: BaseException, topic: str | None = None) -> InputError:
        what = str(e).strip() or type(e).__name__
        where = f"{self.path}: {topic}" if topic else str(self.path)
        return InputError(
            f"the bag cannot be read ({what[:300]})",
            where,
            "the file is cut off, damaged or not a ROS bag: `ros2 bag info` "
            "(ROS 1: `rosbag info`) says which; `ros2 bag reindex` (`rosbag "
            "reindex`) rebuilds a lost index",
        )

    @property
    def connections(self) -> list[Any]:
        return [c for r in self.readers for c in r.connections]

    def messages(self, topics: list[str]) -> Iterator[tuple[str, str, int, Any]]:
        """(topic, ROS type, receive time ns, decoded message) of ``topics``, in time order."""
        import heapq

        def one(reader: Any) -> Iterator[tuple[int, Any, Any, bytes]]:
            conns = [c for c in reader.connections if c.topic in topics]
            if conns:
                for conn, t, raw in reader.messages(connections=conns):
                    yield t, conn, reader, raw

        it = heapq.merge(*(one(r) for r in self.readers), key=lambda x: x[0])
        topic = None
        while True:
            try:
                t, conn, reader, raw = next(it)
                topic = conn.topic
                msg = reader.deserialize(raw, conn.msgtype)
            except StopIteration:
                return
            except self.errors as e:
                raise self.error(e, topic) from None
            yield conn.topic, ros_type(conn.msgtype), t, msg

    def close(self) -> None:
        for r in self.readers:
            with contextlib.suppress(*self.errors):
                r.close()
        self.readers = []


@functools.cache
def _typestore() -> Any:
    """ROS 2's standard types and ``EXTRA_MSGS``: for a bag that stores no definitions
    (built once: each reader only reads it)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.LATEST)
    extra: dict = {}
    for name, text in EXTRA_MSGS.items():
        extra.update(get_types_from_msg(text, name))
    store.register(extra)
    return store


@dataclass(frozen=True)
class BagTopic:
    topic: str
    msgtype: str  # as ros_type() writes it
    count: int


def bag_kind(path: Path, files: list[Path]) -> str:
    suffix = files[0].suffix if files else path.suffix
    return {
        ".bag": "ROS 1 bag",
        ".db3": "ROS 2 bag (SQLite3 storage)",
        ".mcap": "ROS 2 bag (MCAP storage)",
    }.get(suffix, "ROS bag")


def read_topics(path: Path) -> tuple[str, int, int, list[BagTopic]]:
    """(kind, start ns, end ns, topics with their types and counts) from the bag's index."""
    files = storage_files(path)
    bag = BagReader(path, files)
    try:
        counts: dict[tuple[str, str], int] = {}
        for c in bag.connections:
            key = (c.topic, ros_type(c.msgtype))
            counts[key] = counts.get(key, 0) + int(c.msgcount)
        topics = [BagTopic(t, m, n) for (t, m), n in sorted(counts.items())]
        full = [r for r in bag.readers if r.message_count]
        start = min((int(r.start_time) for r in full), default=0)
        end = max((int(r.end_time) for r in full), default=0)
    except bag.errors as e:
        raise bag.error(e) from None
    finally:
        bag.close()
    return bag_kind(path, files), start, end, topics
