"""Helpers of the radar tests: cube frames, SMS datagram streams and batches (the
kernels' plain-Python twins are in ``tests/radar/reference.py``)."""

from __future__ import annotations

import dataclasses

import numpy as np

from rdbev_data.radar import (
    BadReason,
    ParsedDatagrams,
    crc16_batch,
    encode_frame_datagrams,
    make_datagram_batch,
)
from rdbev_data.radar._headers import (
    DEBUG_HEADER_SIZE,
    MIN_TRANSPORT_HEADER,
    PORT_HEADER_SIZE,
    START_BYTE,
    AppProtocol,
    DebugFlag,
    TransportFlag,
)
from rdbev_data.records import BinProperties, CubeFrame, DatagramBatch

# float32-exact, so the footer round trip is bit for bit
PROPS = BinProperties(speed_per_bin_mps=0.125, range_per_bin_m=0.3125, bins_per_speed=8.0)


def make_frame(
    shape=(2, 3, 5, 4), *, seed=0, frame_counter=7, sensor_time=123_456_789_000, time_ns=0, **kw
) -> CubeFrame:
    rng = np.random.default_rng(seed)
    cube = rng.integers(-32768, 32768, size=(*shape, 2), dtype=np.int16)
    return CubeFrame(
        cube=cube,
        frame_counter=frame_counter,
        sensor_time=sensor_time,
        time_ns=time_ns,
        bin_properties=kw.pop("bin_properties", PROPS),
        **kw,
    )


def stream(frames: list[CubeFrame], *, message_counter: int = 0, **kw) -> list[list[bytes]]:
    """Datagrams of consecutive frames, message counter continuing across frames."""
    out = []
    for frame in frames:
        dgs = encode_frame_datagrams(frame, message_counter=message_counter, **kw)
        message_counter = (message_counter + len(dgs)) % 65536
        out.append(dgs)
    return out


def batch_of(datagrams: list[bytes], time_ns=0, udp_port=55555, **kw) -> DatagramBatch:
    return make_datagram_batch(datagrams, time_ns, udp_port, **kw)


def assert_same_frame(got: CubeFrame, want: CubeFrame, **overrides) -> None:
    """Field-by-field equality, cube bit for bit; ``overrides`` name expected values."""
    assert got.cube.dtype == np.int16
    assert got.cube.shape == want.cube.shape
    assert np.array_equal(got.cube, want.cube)
    expected = {f.name: getattr(want, f.name) for f in dataclasses.fields(want) if f.name != "cube"}
    expected.update(overrides)
    actual = {name: getattr(got, name) for name in expected}
    assert actual == expected


def rewrap(datagram: bytes, *, payload: bytes | None = None, **fields) -> bytes:
    """The datagram with a new payload and/or transport fields (CRC recomputed)."""
    from rdbev_data.radar import encode_sms_header, parse_sms_header

    h = parse_sms_header(datagram)
    if payload is None:
        payload = datagram[h.header_length : h.header_length + h.payload_length]
    kw = {
        "message_counter": h.message_counter,
        "client_id": h.client_id,
        "data_id": h.data_id,
        "segmentation": h.segmentation,
    }
    kw.update(fields)
    return encode_sms_header(len(payload), h.app_protocol, **kw) + payload


def payload_of(datagram: bytes) -> bytes:
    from rdbev_data.radar import parse_sms_header

    h = parse_sms_header(datagram)
    return datagram[h.header_length : h.header_length + h.payload_length]


def debug_flags_of(datagram: bytes) -> int:
    return payload_of(datagram)[4]


# -- the numpy formulation of the batch header parser (rdbev_data.radar._bulk) --------------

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
