"""MCAP record layer: walking records in bulk and parsing the few record types we need.

Hand-written for the same reason as the capture readers: the ``mcap`` library builds a
Python object per message record, while a numba walk over a decompressed chunk yields
offset arrays for thousands of messages at once; it also lets a cut file deliver every
complete record before the cut.  Layout per the MCAP specification (all little-endian):
record = opcode u8, length u64, body.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numba
import numpy as np

from ._window import stop_before_record

__all__ = [
    "MAGIC",
    "OP",
    "ChannelRecord",
    "ChunkHeader",
    "ChunkIndexRecord",
    "SchemaRecord",
    "decompress",
    "message_fields",
    "parse_channel",
    "parse_chunk_header",
    "parse_chunk_index",
    "parse_schema",
    "walk_mcap_records",
]

MAGIC = b"\x89MCAP0\r\n"
FOOTER_BYTES = 1 + 8 + 20 + len(MAGIC)
MESSAGE_HEADER_BYTES = 22  # channel u16, sequence u32, log_time u64, publish_time u64
_MAX_RECORD_BYTES = 1 << 40
MAX_UNCOMPRESSED_BYTES = 1 << 32  # one chunk; writers make chunks of a few MB
_PIECE_BYTES = 4 << 20
_FAST_BYTES = 64 << 20


class OP:
    HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
    MESSAGE_INDEX, CHUNK_INDEX, STATISTICS, DATA_END = 0x07, 0x08, 0x0B, 0x0F


@numba.njit(cache=True, nogil=True)
def walk_mcap_records(
    buf: np.ndarray, pos: int, end: int, op: np.ndarray, body: np.ndarray, length: np.ndarray
) -> tuple[int, int, int, int]:
    """Walk complete records of ``buf[pos:end]``: opcode, body offset and body length
    into the outputs.  Returns ``(n, next_pos, status, need)`` (see ``_window``)."""
    cap = op.shape[0]
    n = 0
    while True:
        stop, need = stop_before_record(pos, end, n, cap, 9, 9)
        if stop >= 0:
            return n, pos, stop, need
        ln = 0
        for k in range(8):
            ln |= int(buf[pos + 1 + k]) << (8 * k)
        if ln < 0 or ln > _MAX_RECORD_BYTES:
            return n, pos, 3, 0
        if pos + 9 + ln > end:
            return n, pos, 1, 9 + ln
        op[n] = buf[pos]
        body[n] = pos + 9
        length[n] = ln
        n += 1
        pos += 9 + ln


@numba.njit(cache=True, nogil=True)
def message_fields(
    buf: np.ndarray, body: np.ndarray, length: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Channel id (int32, -1 if the record is too short), log time (int64), data offset
    and data length of Message records with bodies at ``body``."""
    n = body.shape[0]
    chan = np.full(n, -1, np.int32)
    log_time = np.zeros(n, np.int64)
    data_off = np.zeros(n, np.int64)
    data_len = np.zeros(n, np.int64)
    for i in range(n):
        b = body[i]
        if length[i] < 22:
            continue
        chan[i] = np.int32(buf[b]) | (np.int32(buf[b + 1]) << 8)
        t = np.int64(0)
        for k in range(8):
            t |= np.int64(buf[b + 6 + k]) << (8 * k)
        log_time[i] = t
        data_off[i] = b + 22
        data_len[i] = length[i] - 22
    return chan, log_time, data_off, data_len


class _Cursor:
    """Sequential little-endian field reads from one record body."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.pos = 0

    def take(self, fmt: str) -> tuple[int, ...]:
        values = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += struct.calcsize("<" + fmt)
        return values

    def bytes32(self) -> bytes:
        (n,) = self.take("I")
        if self.pos + n > len(self.data):
            raise ValueError("field runs past the end of its record")
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def string(self) -> str:
        return self.bytes32().decode()


@dataclass(frozen=True)
class SchemaRecord:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class ChannelRecord:
    id: int
    schema_id: int
    topic: str
    message_encoding: str


@dataclass(frozen=True)
class ChunkHeader:
    start_ns: int
    end_ns: int
    uncompressed_size: int
    compression: str
    records_offset: int  # into the chunk body
    records_length: int


@dataclass(frozen=True)
class ChunkIndexRecord:
    start_ns: int
    end_ns: int
    chunk_offset: int  # file offset of the chunk record (its opcode byte)
    chunk_length: int  # whole record, opcode and length included
    message_index_length: int
    compression: str


def parse_schema(body: bytes) -> SchemaRecord:
    c = _Cursor(body)
    (sid,) = c.take("H")
    return SchemaRecord(sid, c.string(), c.string(), c.bytes32())


def parse_channel(body: bytes) -> ChannelRecord:
    c = _Cursor(body)
    cid, sid = c.take("HH")
    return ChannelRecord(cid, sid, c.string(), c.string())


def parse_chunk_header(body: bytes) -> ChunkHeader:
    c = _Cursor(body)
    start, end, usize, _crc = c.take("QQQI")
    compression = c.string()
    (rlen,) = c.take("Q")
    if c.pos + rlen > len(body):
        raise ValueError("chunk records run past the end of the chunk record")
    return ChunkHeader(start, end, usize, compression, c.pos, rlen)


def parse_chunk_index(body: bytes) -> ChunkIndexRecord:
    c = _Cursor(body)
    start, end, offset, length = c.take("QQQQ")
    c.bytes32()  # message index offsets per channel: not needed, the block follows the chunk
    (mi_len,) = c.take("Q")
    return ChunkIndexRecord(start, end, offset, length, mi_len, c.string())


def decompress(data: bytes, compression: str, uncompressed_size: int) -> bytes:
    """Chunk records: raises ValueError for an unknown compression or corrupt data."""
    if compression == "":
        return data
    if not 0 <= uncompressed_size <= MAX_UNCOMPRESSED_BYTES:
        raise ValueError(
            f"chunk declares {uncompressed_size} uncompressed bytes (at most "
            f"{MAX_UNCOMPRESSED_BYTES} are read)"
        )
    if compression == "zstd":
        import zstandard

        # decompress() allocates the frame's content size (or max_output_size) up front,
        # so only chunks of a plausible size take that fast path; larger ones are
        # streamed in pieces and can never allocate more than they really inflate to.
        pieces, total = [], 0
        try:
            if (
                uncompressed_size <= _FAST_BYTES
                and zstandard.frame_content_size(data) == uncompressed_size
            ):
                pieces = [zstandard.ZstdDecompressor().decompress(data)]
                total = len(pieces[0])
            else:
                with zstandard.ZstdDecompressor().stream_reader(data) as reader:
                    while total <= uncompressed_size and (piece := reader.read(_PIECE_BYTES)):
                        total += len(piece)
                        pieces.append(piece)
        except zstandard.ZstdError as exc:
            raise ValueError(f"zstd: {exc}") from exc
        if total != uncompressed_size:
            got = "more" if total > uncompressed_size else f"{total} bytes"
            raise ValueError(f"zstd: the chunk inflates to {got}; it declares {uncompressed_size}")
        return pieces[0] if len(pieces) == 1 else b"".join(pieces)
    if compression == "lz4":
        import lz4.frame

        try:
            return bytes(lz4.frame.decompress(data))
        except RuntimeError as exc:
            raise ValueError(f"lz4: {exc}") from exc
    raise ValueError(f"chunk compression {compression!r} is not supported (use '', zstd, lz4)")
