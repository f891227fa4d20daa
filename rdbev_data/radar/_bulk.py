"""Bulk parsing of a :class:`~rdbev_data.records.DatagramBatch`: every header field of
every datagram as numpy arrays, without a Python object per datagram.

One numba loop over the datagrams reads and checks every header, header CRC included
(``_parse_kernel``; its numpy formulation is the reference in ``tests/radar``).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from ..errors import DecodeError
from ..records import DatagramBatch
from ._crc import CRC16_TABLE
from ._headers import (
    DEBUG_HEADER_SIZE,
    MIN_TRANSPORT_HEADER,
    PORT_HEADER_SIZE,
    START_BYTE,
    AppProtocol,
    DebugFlag,
    TransportFlag,
)

__all__ = [
    "BAD_REASONS",
    "BadReason",
    "ParsedDatagrams",
    "make_datagram_batch",
    "parse_datagrams",
]


class BadReason(enum.IntEnum):
    """Why a datagram is bad (0 = good).  The first four are transport-level."""

    OK = 0
    START_BYTE = 1  # first byte is not 0x7E
    HEADER_LENGTH = 2  # header length byte does not match the flags
    LENGTH = 3  # datagram shorter than the minimal header or than H + L
    CRC = 4  # header CRC mismatch
    DEBUG_HEADER = 5  # app protocol 5 payload without a readable debug header
    PORT_HEADER = 6  # app protocol 8 payload shorter than a port header


BAD_REASONS: tuple[str, ...] = tuple(r.name.lower() for r in BadReason if r)


@dataclass
class ParsedDatagrams:
    """Header fields of n datagrams (arrays of length n).

    ``reason`` is a :class:`BadReason` code; the other fields are meaningful only where
    ``reason == 0``.  Positions are absolute byte offsets into the batch buffer.
    ``message_counter`` is -1 where the counter field is absent; ``frame_counter`` and
    ``debug_flags`` are -1 outside application protocol 5; ``port_id`` is -1 where no
    port header is read (app 8 datagrams, app 5 start and footer datagrams have one).
    """

    reason: np.ndarray  # int8
    length: np.ndarray  # int64, datagram length
    app_protocol: np.ndarray  # int64
    flags: np.ndarray  # int64
    payload_start: np.ndarray  # int64
    payload_length: np.ndarray  # int64
    message_counter: np.ndarray  # int64
    frame_counter: np.ndarray  # int64
    debug_flags: np.ndarray  # int64
    port_id: np.ndarray  # int64
    segmented: np.ndarray  # bool

    def __len__(self) -> int:
        return int(self.reason.shape[0])


_MESSAGE_COUNTER = int(TransportFlag.MESSAGE_COUNTER)
_CLIENT_ID = int(TransportFlag.CLIENT_ID)
_DATA_ID = int(TransportFlag.DATA_ID)
_SEGMENTATION = int(TransportFlag.SEGMENTATION)
_APP_DEBUG = int(AppProtocol.DEBUG)
_APP_PORT = int(AppProtocol.PORT_DATA)
_FLAG_START = int(DebugFlag.START)
_FLAG_FOOTER = int(DebugFlag.FOOTER)
_R_START, _R_HEADER_LENGTH, _R_LENGTH, _R_CRC = 1, 2, 3, 4  # BadReason, checked below
_R_DEBUG, _R_PORT = 5, 6
assert (BadReason.START_BYTE, BadReason.HEADER_LENGTH, BadReason.LENGTH, BadReason.CRC) == (
    _R_START,
    _R_HEADER_LENGTH,
    _R_LENGTH,
    _R_CRC,
) and (BadReason.DEBUG_HEADER, BadReason.PORT_HEADER) == (_R_DEBUG, _R_PORT)


@numba.njit(cache=True, inline="always")
def _byte(data: np.ndarray, start: int, length: int, k: int) -> int:
    """Byte ``k`` of the range ``data[start:][:length]``, 0 past its end."""
    return int(data[start + k]) if k < length else 0


@numba.njit(cache=True, inline="always")
def _be_at(data: np.ndarray, start: int, length: int, k: int, width: int) -> int:
    """Big-endian unsigned integer of bytes ``k .. k + width`` of the range (0 past its end)."""
    value = 0
    for j in range(k, k + width):
        value = (value << 8) | _byte(data, start, length, j)
    return value


@numba.njit(cache=True, nogil=True)
def _parse_kernel(
    data: np.ndarray, starts: np.ndarray, lengths: np.ndarray, table: np.ndarray
) -> tuple[np.ndarray, ...]:
    """The fields of :class:`ParsedDatagrams` in order, less ``length``; one datagram at a time.

    One loop instead of some fifty numpy passes over the batch (each allocating
    arrays), which took a third of the assembler's time; the same definitions, checked
    against the numpy formulation in ``tests/radar``.  ``table``: the CRC-16 table.
    """
    n = starts.shape[0]
    reason = np.zeros(n, np.int8)
    app_protocol = np.empty(n, np.int64)
    flags_out = np.empty(n, np.int64)
    payload_start = np.empty(n, np.int64)
    payload_length = np.empty(n, np.int64)
    message_counter = np.full(n, -1, np.int64)
    frame_counter = np.full(n, -1, np.int64)
    debug_flags = np.full(n, -1, np.int64)
    port_id = np.full(n, -1, np.int64)
    segmented = np.zeros(n, np.bool_)
    for i in range(n):
        s, size = starts[i], lengths[i]
        h = _byte(data, s, size, 2)
        length = _be_at(data, s, size, 3, 2)
        app = _byte(data, s, size, 5)
        flags = _be_at(data, s, size, 6, 4)
        flags_out[i] = flags
        payload_start[i] = s + h
        payload_length[i] = length
        app_protocol[i] = app if size >= 6 else -1
        expected_h = (
            MIN_TRANSPORT_HEADER
            + 2 * ((flags & _MESSAGE_COUNTER) != 0)
            + 4 * ((flags & _CLIENT_ID) != 0)
            + 2 * ((flags & _DATA_ID) != 0)
            + 2 * ((flags & _SEGMENTATION) != 0)
        )
        if size >= 1 and _byte(data, s, size, 0) != START_BYTE:
            reason[i] = _R_START
            continue
        if size < MIN_TRANSPORT_HEADER:
            reason[i] = _R_LENGTH
            continue
        if h != expected_h:
            reason[i] = _R_HEADER_LENGTH
            continue
        if size < h + length:
            reason[i] = _R_LENGTH
            continue
        crc = 0xFFFF
        for j in range(s, s + h - 2):
            crc = ((crc << 8) & 0xFFFF) ^ int(table[((crc >> 8) ^ int(data[j])) & 0xFF])
        if (int(data[s + h - 2]) << 8 | int(data[s + h - 1])) != crc:
            reason[i] = _R_CRC
            continue
        if flags & _MESSAGE_COUNTER:
            message_counter[i] = _be_at(data, s, size, 10, 2)
        seg = (flags & _SEGMENTATION) != 0
        segmented[i] = seg
        p = s + h
        first_word = _be_at(data, p, length, 0, 4)
        if app == _APP_DEBUG:
            dflag = _byte(data, p, length, 4)
            if length < DEBUG_HEADER_SIZE or dflag > _FLAG_FOOTER:
                reason[i] = _R_DEBUG
                continue
            frame_counter[i] = first_word
            debug_flags[i] = dflag
            # start-of-frame and footer datagrams carry a port header after the debug header
            if ((dflag == _FLAG_START) | (dflag == _FLAG_FOOTER)) and (
                length >= DEBUG_HEADER_SIZE + PORT_HEADER_SIZE
            ):
                port_id[i] = _be_at(data, p, length, DEBUG_HEADER_SIZE, 4)
        elif app == _APP_PORT and not seg:
            if length < PORT_HEADER_SIZE:
                reason[i] = _R_PORT
                continue
            port_id[i] = first_word
    return (
        reason,
        app_protocol,
        flags_out,
        payload_start,
        payload_length,
        message_counter,
        frame_counter,
        debug_flags,
        port_id,
        segmented,
    )


def parse_datagrams(data: np.ndarray, offsets: np.ndarray) -> ParsedDatagrams:
    """Parse and check every datagram ``data[offsets[i]:offsets[i+1]]``.

    Checks, in order: start byte, minimal length, header length against the flags,
    length against H + L, header CRC; then for app 5 a debug header (8 bytes, flags
    0..3) and for unsegmented app 8 a port header.  Never raises on content; raises
    :class:`DecodeError` when ``offsets`` do not index ``data``.
    """
    data = np.ascontiguousarray(data, dtype=np.uint8).reshape(-1)
    offsets = np.asarray(offsets, dtype=np.int64)
    if (
        offsets.ndim != 1
        or offsets.size == 0
        or offsets[0] < 0
        or offsets[-1] > data.size
        or bool((offsets[1:] < offsets[:-1]).any())
    ):
        raise DecodeError(
            f"datagram batch offsets {offsets[:3].tolist()!r}...{offsets[-3:].tolist()!r} do not "
            f"index a {data.size}-byte buffer (need n + 1 non-decreasing offsets in [0, size])"
        )
    starts = offsets[:-1]
    lengths = offsets[1:] - starts
    # the kernel returns the fields of ParsedDatagrams in order, all but ``length``
    reason, *fields = _parse_kernel(data, starts, lengths, CRC16_TABLE)
    return ParsedDatagrams(reason, lengths, *fields)


def make_datagram_batch(
    payloads: Sequence[bytes | bytearray | memoryview],
    time_ns: int | Sequence[int] | np.ndarray = 0,
    udp_port: int | Sequence[int] | np.ndarray = -1,
    *,
    stream: str = "",
    header_stamp_ns: Sequence[int] | np.ndarray | None = None,
) -> DatagramBatch:
    """A :class:`DatagramBatch` from a list of datagrams (tests, simulator, tools).

    ``time_ns`` and ``udp_port`` are one value for all datagrams or one per datagram.
    """
    n = len(payloads)
    lengths = np.fromiter((len(p) for p in payloads), dtype=np.int64, count=n)
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(lengths, out=offsets[1:])
    data = np.frombuffer(b"".join(bytes(p) for p in payloads), dtype=np.uint8).copy()

    def per_datagram(name: str, value: object, dtype: type) -> np.ndarray:
        arr: np.ndarray = np.asarray(value, dtype=dtype)
        if arr.ndim == 0:
            return np.full(n, arr, dtype=dtype)
        if arr.shape != (n,):
            raise ValueError(f"{name} has shape {arr.shape!r}; give one value or {n} values")
        return arr

    stamps = (
        None
        if header_stamp_ns is None
        else per_datagram("header_stamp_ns", header_stamp_ns, np.int64)
    )
    return DatagramBatch(
        data=data,
        offsets=offsets,
        time_ns=per_datagram("time_ns", time_ns, np.int64),
        udp_port=per_datagram("udp_port", udp_port, np.int32),
        stream=stream,
        header_stamp_ns=stamps,
    )
