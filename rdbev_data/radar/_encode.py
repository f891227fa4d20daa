"""Encoder of the SMS cube stream: one :class:`~rdbev_data.records.CubeFrame` to the
datagrams a DRVEGRD radar would send (the decoder's round-trip partner; the simulator
writes its logs with it).

Transport flags are those of real captures (message counter, no payload CRC, client
id: 0x0D, header length 18).  A frame is: start of frame (debug header, port header
with port id 5, cube header, padding, first data bytes), data datagrams, end of data
(the last data bytes; never empty), footer (port id 63, bin properties).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..records import BinProperties, CubeFrame
from ._crc import crc16_batch
from ._cube import cube_of
from ._headers import (
    CUBE_HEADER_SIZE,
    DEBUG_HEADER_SIZE,
    FOOTER_BODY_SIZE,
    PORT_HEADER_SIZE,
    PORT_ID_CUBE,
    PORT_ID_FOOTER,
    START_BYTE,
    AppProtocol,
    CubeHeader,
    DebugFlag,
    DebugHeader,
    EncodeError,
    PortHeader,
    TransportFlag,
    encode_bin_properties,
    encode_cube_header,
    encode_debug_header,
    encode_port_header,
)

__all__ = ["DEFAULT_BIN_PROPERTIES", "WIRE_AXIS_ORDER", "encode_frame_datagrams"]

WIRE_AXIS_ORDER: tuple[str, ...] = ("chirp", "range", "rx", "doppler")  # known firmware
DEFAULT_BIN_PROPERTIES = BinProperties(
    speed_per_bin_mps=0.1, range_per_bin_m=0.33, bins_per_speed=10.0
)
_CUBE_AXES = {"chirp": 0, "rx": 1, "range": 2, "doppler": 3}  # CubeFrame.cube axes
_FLAGS = int(TransportFlag.MESSAGE_COUNTER | TransportFlag.NO_PAYLOAD_CRC | TransportFlag.CLIENT_ID)
_H = 18


def _check(name: str, value: int, lo: int, hi: int) -> None:
    if not lo <= value <= hi:
        raise EncodeError(f"{name} {value!r} does not fit the SMS stream; use {lo}..{hi}")


def dense_cube_header(
    shape: Sequence[int], axis_order: Sequence[str], real_first: bool, **fields: int
) -> CubeHeader:
    """The cube header of a dense volume of ``shape`` (chirp, rx, range, doppler) sent
    with ``axis_order`` outermost first: 4-byte elements, real then imaginary int16
    when ``real_first``; ``fields`` gives the other header fields (``first_range_gate``
    is required)."""
    sizes = dict(zip(("chirp", "rx", "range", "doppler"), shape, strict=True))
    strides: dict[str, int] = {}
    step = 4
    for axis in reversed(tuple(axis_order)):
        strides[axis] = step
        step *= sizes[axis]
    return CubeHeader(
        imag_offset=2 if real_first else 0,
        real_offset=0 if real_first else 2,
        range_stride=strides["range"],
        doppler_stride=strides["doppler"],
        rx_stride=strides["rx"],
        chirp_stride=strides["chirp"],
        n_range=sizes["range"],
        n_doppler=sizes["doppler"],
        n_rx=sizes["rx"],
        n_chirp=sizes["chirp"],
        **fields,
    )


def _transport_headers(
    payload_lengths: np.ndarray, counters: np.ndarray, client_id: int
) -> np.ndarray:
    """(n, 18) uint8 transport headers with their CRCs, built in bulk."""
    n = payload_lengths.size
    hdr = np.zeros((n, _H), dtype=np.uint8)
    hdr[:, 0] = START_BYTE
    hdr[:, 1] = 1
    hdr[:, 2] = _H
    hdr[:, 3] = payload_lengths >> 8
    hdr[:, 4] = payload_lengths & 0xFF
    hdr[:, 5] = AppProtocol.DEBUG
    hdr[:, 6:10] = np.frombuffer(_FLAGS.to_bytes(4, "big"), dtype=np.uint8)
    hdr[:, 10] = counters >> 8
    hdr[:, 11] = counters & 0xFF
    hdr[:, 12:16] = np.frombuffer(client_id.to_bytes(4, "big"), dtype=np.uint8)
    flat = hdr.reshape(-1)
    crc = crc16_batch(flat, np.arange(n, dtype=np.int64) * _H, np.full(n, _H - 2, dtype=np.int64))
    hdr[:, 16] = crc >> 8
    hdr[:, 17] = crc & 0xFF
    return hdr


def encode_frame_datagrams(
    frame: CubeFrame,
    *,
    message_counter: int = 0,
    little_endian: bool = False,
    datagram_size: int = 1458,
    client_id: int = 1,
    padding_bytes: int = 0,
    axis_order: Sequence[str] = WIRE_AXIS_ORDER,
    real_first: bool = False,
    excess_bytes: int = 0,
) -> list[bytes]:
    """The datagrams of one frame, each at most ``datagram_size`` bytes in total.

    The message counter starts at ``message_counter`` and wraps at 65536: the next
    frame continues at ``(message_counter + len(datagrams)) % 65536``.  The body (cube
    header, cube data, footer floats) is little-endian when ``little_endian`` (port
    header endianness byte 2).  ``axis_order`` (a permutation of chirp, range, rx,
    doppler), ``real_first`` and ``excess_bytes`` (zero bytes sent after the volume)
    mimic other firmware; the cube header's strides always describe what is sent.
    """
    cube = cube_of(frame)
    n_chirp, n_rx, n_range, n_doppler, _ = cube.shape
    _check("chirp types", n_chirp, 1, 127)
    _check("rx channels", n_rx, 1, 127)
    _check("range gates", n_range, 1, 32767)
    _check("Doppler bins", n_doppler, 1, 32767)
    _check("frame_counter", frame.frame_counter, 0, 0xFFFFFFFF)
    _check("sensor_time", frame.sensor_time, 0, 2**64 - 1)
    _check("first_range_gate", frame.first_range_gate, -32768, 32767)
    _check("element_type", frame.element_type, -128, 127)
    _check("message_counter", message_counter, 0, 0xFFFF)
    _check("client_id", client_id, 0, 0xFFFFFFFF)
    _check("padding_bytes", padding_bytes, 0, 127)
    _check("excess_bytes", excess_bytes, 0, 2**31)
    start_overhead = _H + DEBUG_HEADER_SIZE + PORT_HEADER_SIZE + CUBE_HEADER_SIZE + padding_bytes
    _check("datagram_size", datagram_size, start_overhead + 1, _H + 0xFFFF)
    if sorted(axis_order) != sorted(_CUBE_AXES):
        raise EncodeError(
            f"axis_order {tuple(axis_order)!r} must be a permutation of {WIRE_AXIS_ORDER!r}"
        )

    perm = [_CUBE_AXES[a] for a in axis_order]
    wire = cube.transpose(*perm, 4)
    if not real_first:
        wire = wire[..., ::-1]
    dtype = np.dtype("<i2" if little_endian else ">i2")
    body = np.ascontiguousarray(wire, dtype=dtype).tobytes() + bytes(excess_bytes)
    cube_header = dense_cube_header(
        cube.shape[:4],
        axis_order,
        real_first,
        first_range_gate=frame.first_range_gate,
        element_type=frame.element_type,
        padding_bytes=padding_bytes,
    )
    volume = 4 * cube_header.n_elements
    endianness = 2 if little_endian else 1
    port = encode_port_header(
        PortHeader(
            port_id=PORT_ID_CUBE,
            timestamp=frame.sensor_time,
            port_size=min(PORT_HEADER_SIZE + CUBE_HEADER_SIZE + padding_bytes + volume, 0xFFFFFFFF),
            body_endianness=endianness,
        )
    )
    start_prefix = (
        port + encode_cube_header(cube_header, little_endian=little_endian) + bytes(padding_bytes)
    )

    # Chunking: the start carries what fits, the end of data always carries >= 1 byte.
    total = len(body)
    first = min(datagram_size - start_overhead, total - 1)
    per_data = datagram_size - _H - DEBUG_HEADER_SIZE
    rest = total - first
    n_data = -(-rest // per_data)
    cuts = [0, first] + [min(first + per_data * (i + 1), total) for i in range(n_data)]

    props = frame.bin_properties or DEFAULT_BIN_PROPERTIES
    footer = encode_port_header(
        PortHeader(
            port_id=PORT_ID_FOOTER,
            timestamp=frame.sensor_time,
            port_size=PORT_HEADER_SIZE + FOOTER_BODY_SIZE,
            body_endianness=endianness,
        )
    ) + encode_bin_properties(props, little_endian=little_endian)

    fc = frame.frame_counter
    payloads: list[bytes] = [encode_debug_header(DebugHeader(fc, DebugFlag.START)) + start_prefix]
    payloads[0] += body[: cuts[1]]
    data_head = encode_debug_header(DebugHeader(fc, DebugFlag.DATA))
    end_head = encode_debug_header(DebugHeader(fc, DebugFlag.END))
    for i in range(1, len(cuts) - 1):
        head = end_head if i == len(cuts) - 2 else data_head
        payloads.append(head + body[cuts[i] : cuts[i + 1]])
    payloads.append(encode_debug_header(DebugHeader(fc, DebugFlag.FOOTER)) + footer)

    n = len(payloads)
    lengths = np.fromiter((len(p) for p in payloads), dtype=np.int64, count=n)
    counters = (message_counter + np.arange(n, dtype=np.int64)) % 0x10000
    headers = _transport_headers(lengths, counters, client_id)
    return [headers[i].tobytes() + payloads[i] for i in range(n)]
