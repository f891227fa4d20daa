"""Bulk parsing of a :class:`~rdbev_data.records.DatagramBatch`: every header field of
every datagram as numpy arrays, without a Python object per datagram.

Header bytes are gathered into small (n, k) matrices with vectorised indexing; the
header CRCs are computed in one numba kernel (:func:`._crc.crc16_batch`).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import DecodeError
from ..records import DatagramBatch
from ._crc import crc16_batch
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

_FIXED = 12  # start byte .. flags (10) + the message counter, when present (2)
_PEEK = 5  # payload bytes read for every datagram: a debug header's frame counter and flags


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


def _gather(data: np.ndarray, starts: np.ndarray, lengths: np.ndarray, k: int) -> np.ndarray:
    """uint8 (n, k): the first k bytes of each range ``data[starts[i]:][:lengths[i]]``,
    0 past its end.  Rows are copied from a sliding-window view (no index matrix)."""
    n = starts.size
    if data.size < k:
        data = np.concatenate([data, np.zeros(k - data.size, dtype=np.uint8)])
    windows = np.lib.stride_tricks.sliding_window_view(data, k)
    out = windows[np.clip(starts, 0, data.size - k)]
    short = np.flatnonzero(lengths < k)
    if short.size:
        cols = np.arange(k)
        rows = np.minimum(starts[short, None] + cols, data.size - 1)
        out[short] = np.where(cols < lengths[short, None], data[rows], 0)
    return out if n else np.zeros((0, k), dtype=np.uint8)


def _be(cols: np.ndarray) -> np.ndarray:
    """Big-endian unsigned integer from uint8 byte columns (n, w) -> int64 (n,)."""
    value = np.zeros(cols.shape[0], dtype=np.int64)
    for j in range(cols.shape[1]):
        value <<= 8
        value |= cols[:, j]
    return value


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
    hdr = _gather(data, starts, lengths, _FIXED)

    h = hdr[:, 2].astype(np.int64)
    payload_length = _be(hdr[:, 3:5])
    app = hdr[:, 5].astype(np.int64)
    flags = _be(hdr[:, 6:10])
    has_counter = (flags & TransportFlag.MESSAGE_COUNTER) != 0
    expected_h = (
        MIN_TRANSPORT_HEADER
        + 2 * has_counter
        + 4 * ((flags & TransportFlag.CLIENT_ID) != 0)
        + 2 * ((flags & TransportFlag.DATA_ID) != 0)
        + 2 * ((flags & TransportFlag.SEGMENTATION) != 0)
    )
    bad_start = (lengths >= 1) & (hdr[:, 0] != START_BYTE)
    too_short = lengths < MIN_TRANSPORT_HEADER
    bad_h = h != expected_h
    truncated = lengths < h + payload_length
    before_crc = ~(bad_start | too_short | bad_h | truncated)
    crc_len = np.where(before_crc, h - 2, 0)
    crc_pos = np.where(before_crc, starts + crc_len, 0)
    stored = _be(_gather(data, crc_pos, np.where(before_crc, 2, 0), 2))
    computed = crc16_batch(data, starts, crc_len)
    bad_crc = before_crc & (stored != computed)
    reason = np.select(
        [bad_start, too_short, bad_h, truncated, bad_crc],
        [
            BadReason.START_BYTE,
            BadReason.LENGTH,
            BadReason.HEADER_LENGTH,
            BadReason.LENGTH,
            BadReason.CRC,
        ],
        BadReason.OK,
    ).astype(np.int8)
    good = reason == 0

    payload_start = starts + h
    peek_len = np.where(good, payload_length, 0)
    pay = _gather(data, np.where(good, payload_start, 0), peek_len, _PEEK)
    message_counter = np.where(has_counter & good, _be(hdr[:, 10:12]), -1)
    segmented = good & ((flags & TransportFlag.SEGMENTATION) != 0)

    is_debug = good & (app == AppProtocol.DEBUG)
    debug_flags = np.where(is_debug, pay[:, 4].astype(np.int64), -1)
    bad_debug = is_debug & ((payload_length < DEBUG_HEADER_SIZE) | (debug_flags > DebugFlag.FOOTER))
    is_debug &= ~bad_debug
    first_word = _be(pay[:, 0:4])
    frame_counter = np.where(is_debug, first_word, -1)
    debug_flags = np.where(is_debug, debug_flags, -1)
    is_port = good & (app == AppProtocol.PORT_DATA) & ~segmented
    bad_port = is_port & (payload_length < PORT_HEADER_SIZE)
    is_port &= ~bad_port
    port_id = np.where(is_port, first_word, -1)
    # start-of-frame and footer datagrams (few) carry a port header after the debug header
    edge = np.flatnonzero(
        is_debug
        & ((debug_flags == DebugFlag.START) | (debug_flags == DebugFlag.FOOTER))
        & (payload_length >= DEBUG_HEADER_SIZE + PORT_HEADER_SIZE)
    )
    if edge.size:
        at = payload_start[edge] + DEBUG_HEADER_SIZE
        port_id[edge] = _be(_gather(data, at, np.full(edge.size, 4), 4))
    reason[bad_debug] = BadReason.DEBUG_HEADER
    reason[bad_port] = BadReason.PORT_HEADER
    return ParsedDatagrams(
        reason=reason,
        length=lengths,
        app_protocol=np.where(lengths >= 6, app, -1),
        flags=flags,
        payload_start=payload_start,
        payload_length=payload_length,
        message_counter=message_counter,
        frame_counter=frame_counter,
        debug_flags=debug_flags,
        port_id=port_id,
        segmented=segmented,
    )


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
