"""Bounded reading of MCAP records and chunks, for the session-log reader.

The mcap library trusts the lengths it reads: a damaged length field makes it
allocate gigabytes, a damaged zstd frame header makes zstandard do the same, and
a cut inside a record raises whatever the next ``struct.unpack`` raises. Here every
length is checked against the bytes that are really there before anything is
read or allocated, and every failure is one ``Damaged`` (``Cut`` when the file
simply ends), carrying the byte offset of the record at fault. The record layouts
are those of the MCAP specification (https://mcap.dev/spec); the parsing of
individual records is left to ``mcap.records``, always over an in-memory body.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from io import BytesIO
from typing import IO, Any

MCAP_MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_DATA_END = 0x0F  # the highest opcode of the MCAP specification

RECORD_HEAD = 9  # opcode (1) + length (8)
FOOTER_BYTES = RECORD_HEAD + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc
DATA_END_BYTES = RECORD_HEAD + 4
MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary start, summary offset start, crc
CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc
U32 = struct.Struct("<I")
U64 = struct.Struct("<Q")
COMPRESSIONS = ("", "zstd", "lz4")  # the chunk compressions of the MCAP specification

# A chunk may not claim more than this uncompressed. The project's writer closes a
# chunk at 1 MiB; other writers use up to tens of MiB. The bound keeps a damaged
# size field from allocating the machine's memory.
MAX_CHUNK_BYTES = 1 << 30


class Damaged(Exception):
    """A record that cannot be read; ``offset`` is where the record starts."""

    def __init__(self, what: str, offset: int):
        self.what = what
        self.offset = offset
        super().__init__(f"{what} (record at byte {offset})")


class Cut(Damaged):
    """The file ends inside a record."""


class Unsupported(Damaged):
    """A record that is whole but uses what this reader does not read (a compression)."""


@dataclass(frozen=True)
class ChunkRef:
    """Where a chunk lies and what it holds. ``channel_ids`` is None when unknown."""

    offset: int  # of the chunk record's opcode
    length: int  # of the whole record
    start_ns: int
    end_ns: int
    channel_ids: frozenset[int] | None = None


@dataclass
class ChunkContents:
    start_ns: int
    end_ns: int
    records: list[tuple[int, Any]]  # (opcode, Schema | Channel | (channel id, log time, data))


def read_record(
    f: IO[bytes], pos: int, end: int, wanted: frozenset[int] | None = None
) -> tuple[int, int, bytes]:
    """(opcode, length, body) of the record at ``pos``, which must fit in [pos, end) of
    ``f`` (a file or an mmap); the body of a record whose opcode is not ``wanted`` is
    skipped unread (b"")."""
    f.seek(pos)
    head = f.read(RECORD_HEAD)
    if len(head) < RECORD_HEAD or pos + RECORD_HEAD > end:
        raise Cut("the file ends inside a record header", pos)
    opcode, length = head[0], U64.unpack_from(head, 1)[0]
    if length > end - pos - RECORD_HEAD:
        raise Cut(
            f"record 0x{opcode:02x} claims {length} bytes; only {end - pos - RECORD_HEAD} are left",
            pos,
        )
    if wanted is not None and opcode not in wanted:
        return opcode, length, b""
    body = f.read(length)
    if len(body) != length:
        raise Cut("the file ends inside a record", pos)
    return opcode, length, body


def iter_records(
    f: IO[bytes], start: int, end: int, wanted: frozenset[int] | None = None
) -> Iterator[tuple[int, int, bytes]]:
    """Yield (offset, opcode, body) for the records in [start, end) of ``f``. Bodies of
    records whose opcode is not ``wanted`` are skipped unread (and yielded as b"")."""
    pos = start
    while pos < end:
        opcode, length, body = read_record(f, pos, end, wanted)
        yield pos, opcode, body
        pos += RECORD_HEAD + length


def read_record_at(f: IO[bytes], offset: int, end: int, opcode: int) -> bytes:
    """The body of the record at ``offset``, which must have ``opcode``."""
    for _, op, body in iter_records(f, offset, end):
        if op != opcode:
            raise Damaged(f"expected record 0x{opcode:02x}, found 0x{op:02x}", offset)
        return body
    raise Cut("no record where the index points", offset)


def parse_record(cls: type, body: bytes, offset: int) -> Any:
    """One ``mcap.records`` record from its body; any failure is ``Damaged``."""
    from mcap.data_stream import ReadDataStream

    try:
        return cls.read(ReadDataStream(BytesIO(body)))
    except Exception as e:  # mcap raises struct/EOF/Unicode/Value errors
        raise Damaged(f"bad {cls.__name__} record ({type(e).__name__})", offset) from None


def decompress(compression: str, data: bytes, size: int, offset: int) -> bytes:
    if size > MAX_CHUNK_BYTES:
        raise Damaged(
            f"chunk claims {size} bytes uncompressed, over the {MAX_CHUNK_BYTES} byte limit", offset
        )
    if compression == "":
        return data
    if compression == "lz4":
        return _decompress_lz4(data, size, offset)
    if compression not in COMPRESSIONS:
        raise Unsupported(
            f"chunk compression '{compression}' is not one of MCAP's "
            f"({', '.join(filter(None, COMPRESSIONS))})",
            offset,
        )
    import zstandard

    try:
        claimed = zstandard.get_frame_parameters(data).content_size
        # A frame that states its size is decompressed into that many bytes,
        # whatever the limit passed: check the claim first.
        if claimed != zstandard.CONTENTSIZE_UNKNOWN and claimed != size:
            raise Damaged(f"zstd frame claims {claimed} bytes, the chunk {size}", offset)
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    except (zstandard.ZstdError, MemoryError, ValueError) as e:
        raise Damaged(f"chunk does not decompress ({type(e).__name__}: {e})", offset) from None


def _decompress_lz4(data: bytes, size: int, offset: int) -> bytes:
    """An LZ4 frame (MCAP's other compression), never decompressed past ``size``."""
    import lz4.frame

    try:
        d = lz4.frame.LZ4FrameDecompressor()
        out = d.decompress(data, max_length=size)
        if not d.eof and len(out) >= size:
            raise Damaged(f"lz4 frame holds more than the {size} bytes the chunk claims", offset)
        return out
    except RuntimeError as e:  # lz4 reports every bad frame as RuntimeError
        raise Damaged(f"chunk does not decompress (lz4: {e})", offset) from None


def parse_chunk(body: bytes, offset: int) -> ChunkContents:
    """Decompress one chunk record's body, check its CRC, and split it into records."""
    from mcap.records import Channel, Schema

    n = len(body)
    if n < CHUNK_HEAD.size + 4:
        raise Damaged("chunk record too short", offset)
    start_ns, end_ns, size, crc = CHUNK_HEAD.unpack_from(body, 0)
    pos = CHUNK_HEAD.size
    clen = U32.unpack_from(body, pos)[0]
    pos += 4
    if clen > n - pos - 8:
        raise Damaged("chunk compression name runs past the record", offset)
    try:
        compression = body[pos : pos + clen].decode()
    except UnicodeDecodeError:
        raise Damaged("chunk compression name is not UTF-8", offset) from None
    pos += clen
    dlen = U64.unpack_from(body, pos)[0]
    pos += 8
    if dlen != n - pos:
        raise Damaged(f"chunk data length {dlen} does not fit the record ({n - pos})", offset)
    data = decompress(compression, body[pos:], size, offset)
    if len(data) != size:
        raise Damaged(f"chunk decompressed to {len(data)} bytes, expected {size}", offset)
    if crc != 0 and zlib.crc32(data) != crc:
        raise Damaged("chunk CRC does not match its contents", offset)

    records: list[tuple[int, Any]] = []
    pos, n = 0, len(data)
    while pos < n:
        if n - pos < RECORD_HEAD:
            raise Damaged("chunk ends inside a record header", offset)
        opcode, length = data[pos], U64.unpack_from(data, pos + 1)[0]
        pos += RECORD_HEAD
        if length > n - pos:
            raise Damaged(f"record 0x{opcode:02x} in chunk runs past the chunk's end", offset)
        if opcode == OP_MESSAGE:
            if length < MESSAGE_HEAD.size:
                raise Damaged("message record too short", offset)
            channel_id, _seq, log_time, _pub = MESSAGE_HEAD.unpack_from(data, pos)
            if not start_ns <= log_time <= end_ns:
                raise Damaged("message log time lies outside its chunk's time range", offset)
            records.append(
                (OP_MESSAGE, (channel_id, log_time, data[pos + MESSAGE_HEAD.size : pos + length]))
            )
        elif opcode == OP_SCHEMA:
            records.append((opcode, parse_record(Schema, data[pos : pos + length], offset)))
        elif opcode == OP_CHANNEL:
            records.append((opcode, parse_record(Channel, data[pos : pos + length], offset)))
        pos += length
    return ChunkContents(start_ns, end_ns, records)


def check_crc(data: bytes, crc: int, what: str, offset: int) -> None:
    if crc != 0 and zlib.crc32(data) != crc:
        raise Damaged(f"{what} CRC does not match", offset)


class OffsetBytes(BytesIO):
    """Bytes read from ``base`` of a file, addressed by their offsets in that file."""

    def __init__(self, data: bytes, base: int):
        super().__init__(data)
        self.base = base

    def seek(self, pos: int, whence: int = 0) -> int:
        return super().seek(pos - self.base if whence == 0 else pos, whence) + self.base
