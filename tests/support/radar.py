"""Helpers of the radar tests: cube frames, SMS datagram streams and batches (the
kernels' plain-Python twins are in ``tests/radar/reference.py``)."""

from __future__ import annotations

import dataclasses

import numpy as np

from rdbev_data.radar import encode_frame_datagrams, make_datagram_batch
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
