"""Plain-Python twins of the radar's numba kernels (``rdbev_data/radar/_crc.py``,
``_kernels.py``, ``_bulk.py``): the textbook CRC-16, the copies and the numpy batch
header parser the kernels must match exactly."""

from __future__ import annotations

import numpy as np

from rdbev_data.radar import (
    AppProtocol,
    BadReason,
    DebugFlag,
    ParsedDatagrams,
    TransportFlag,
    crc16_batch,
)
from rdbev_data.radar._headers import (
    DEBUG_HEADER_SIZE,
    MIN_TRANSPORT_HEADER,
    PORT_HEADER_SIZE,
    START_BYTE,
)


def crc16_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE, bit by bit: the textbook definition."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def scatter_copy_reference(src, src_start, length, dst, dst_start) -> int:
    written = 0
    for s, n, d in zip(src_start.tolist(), length.tolist(), dst_start.tolist(), strict=True):
        n = min(n, dst.size - d)
        if d < 0 or n <= 0:
            continue
        dst[d : d + n] = src[s : s + n]
        written += n
    return written


def fill_ranges_reference(mask, start, length, value) -> None:
    for a, n in zip(start.tolist(), length.tolist(), strict=True):
        lo, hi = max(a, 0), min(a + n, mask.size)
        if hi > lo:
            mask[lo:hi] = value


# -- the numpy formulation of the batch header parser (rdbev_data.radar._bulk) ---------

_FIXED = 12  # start byte .. flags (10) + the message counter, when present (2)
_PEEK = 5  # payload bytes read for every datagram: a debug header's frame counter and flags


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


def parse_datagrams_reference(data: np.ndarray, offsets: np.ndarray) -> ParsedDatagrams:
    """The numpy formulation of ``rdbev_data.radar._bulk``'s kernel (valid offsets)."""
    data = np.ascontiguousarray(data, dtype=np.uint8).reshape(-1)
    offsets = np.asarray(offsets, dtype=np.int64)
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
