"""Encoder and assembler are each other's round trip, bit for bit."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.radar import (
    assert_same_frame,
    batch_of,
    debug_flags_of,
    make_frame,
    payload_of,
    stream,
)

from rdbev_data.radar import (
    DEFAULT_BIN_PROPERTIES,
    CubeAssembler,
    EncodeError,
    encode_frame_datagrams,
    make_datagram_batch,
    parse_cube_header,
    parse_debug_header,
    parse_port_header,
    parse_sms_header,
    scan_headers,
)
from rdbev_data.records import CubeFrame

AXES = list(itertools.permutations(("chirp", "range", "rx", "doppler")))


def assemble(datagrams, *, splits=(), time_ns=None, **kw):
    """Feed ``datagrams`` cut at ``splits`` into batches; return (frames, assembler)."""
    assembler = CubeAssembler(**kw)
    times = np.arange(len(datagrams), dtype=np.int64) * 1000 if time_ns is None else time_ns
    out = []
    bounds = [0, *sorted(set(splits)), len(datagrams)]
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        out += assembler.feed(make_datagram_batch(datagrams[a:b], times[a:b], 55555))
    out += assembler.flush()
    return out, assembler


@settings(max_examples=60, deadline=None)
@given(
    shape=st.tuples(st.integers(1, 3), st.integers(1, 4), st.integers(1, 6), st.integers(1, 6)),
    little_endian=st.booleans(),
    axis_order=st.sampled_from(AXES),
    real_first=st.booleans(),
    padding=st.integers(0, 6),
    excess=st.sampled_from([0, 0, 1, 7, 300]),
    size_extra=st.integers(1, 120),
    counter=st.integers(0, 65535),
    n_frames=st.integers(1, 3),
    split_seed=st.integers(0, 2**16),
    first_gate=st.integers(-3, 40),
    element_type=st.integers(-128, 127),
)
def test_round_trip(
    shape,
    little_endian,
    axis_order,
    real_first,
    padding,
    excess,
    size_extra,
    counter,
    n_frames,
    split_seed,
    first_gate,
    element_type,
):
    frames = [
        make_frame(
            shape,
            seed=split_seed + k,
            frame_counter=(2**32 - 2 + k) % 2**32,
            sensor_time=2**64 - 1 - k,
            first_range_gate=first_gate,
            element_type=element_type,
            udp_port=55555,
        )
        for k in range(n_frames)
    ]
    per_frame = stream(
        frames,
        message_counter=counter,
        little_endian=little_endian,
        datagram_size=18 + 8 + 24 + 40 + padding + size_extra,
        padding_bytes=padding,
        axis_order=axis_order,
        real_first=real_first,
        excess_bytes=excess,
    )
    dgs = [d for f in per_frame for d in f]
    rng = np.random.default_rng(split_seed)
    splits = rng.integers(0, len(dgs) + 1, size=rng.integers(0, 4)).tolist()
    out, assembler = assemble(dgs, splits=splits)
    assert len(out) == n_frames
    start = 0
    for got, want, dg in zip(out, frames, per_frame, strict=True):
        assert_same_frame(got, want, time_ns=start * 1000, provenance="strides")
        start += len(dg)
    s = assembler.stats.port(55555)
    assert s.frames_complete == n_frames and s.frames_incomplete == 0 and s.bad_datagrams == 0
    assert s.port_ids == {5: n_frames, 63: n_frames} and s.app_protocols == {5: len(dgs)}


def test_reference_frame():
    frame = make_frame((2, 8, 200, 128), seed=3, udp_port=55555, header_stamp_ns=-1)
    dgs = encode_frame_datagrams(frame, message_counter=65000)
    assert 1140 <= len(dgs) <= 1160
    assert max(len(d) for d in dgs) == 1458
    assert all(len(d) == 1458 for d in dgs[:-2])
    heads = [parse_sms_header(d) for d in dgs]
    assert {(h.header_length, h.flags, h.app_protocol, h.client_id) for h in heads} == {
        (18, 0x0D, 5, 1)
    }
    assert [h.message_counter for h in heads[:3]] == [65000, 65001, 65002]
    assert heads[-1].message_counter == (65000 + len(dgs) - 1) % 65536
    flags = [debug_flags_of(d) for d in dgs]
    assert flags == [1] + [0] * (len(dgs) - 3) + [2, 3]
    start, footer = payload_of(dgs[0]), payload_of(dgs[-1])
    assert parse_debug_header(start).frame_counter == 7
    port = parse_port_header(start, 8)
    assert (port.port_id, port.body_endianness, port.timestamp) == (5, 1, frame.sensor_time)
    cube_header = parse_cube_header(start, 32)
    assert (cube_header.n_chirp, cube_header.n_range, cube_header.n_rx, cube_header.n_doppler) == (
        2,
        200,
        8,
        128,
    )
    assert (cube_header.imag_offset, cube_header.real_offset) == (0, 2)
    assert (cube_header.doppler_stride, cube_header.rx_stride) == (4, 4 * 128)
    assert (cube_header.range_stride, cube_header.chirp_stride) == (4 * 128 * 8, 4 * 128 * 8 * 200)
    assert cube_header.volume_bytes == 1_638_400
    assert parse_port_header(footer, 8).port_id == 63
    # the wire order: [chirp, range, rx, doppler], imaginary int16 first, big-endian
    body = start[72:]
    assert int.from_bytes(body[0:2], "big", signed=True) == frame.cube[0, 0, 0, 0, 1]
    assert int.from_bytes(body[2:4], "big", signed=True) == frame.cube[0, 0, 0, 0, 0]
    assert int.from_bytes(body[512:514], "big", signed=True) == frame.cube[0, 1, 0, 0, 1]
    out, _ = assemble(dgs, splits=[500])
    assert len(out) == 1
    assert_same_frame(out[0], frame, time_ns=0)


@pytest.mark.parametrize("little_endian", [False, True])
def test_little_endian_body(little_endian):
    frame = make_frame((1, 2, 3, 4))
    dgs = encode_frame_datagrams(frame, little_endian=little_endian)
    start = payload_of(dgs[0])
    assert parse_port_header(start, 8).body_endianness == (2 if little_endian else 1)
    assert parse_cube_header(start, 32, little_endian=little_endian).n_doppler == 4
    order = "little" if little_endian else "big"
    assert int.from_bytes(start[72:74], order, signed=True) == frame.cube[0, 0, 0, 0, 1]
    out, _ = assemble(dgs)
    assert_same_frame(out[0], frame, time_ns=0, udp_port=55555)


def test_default_bin_properties_and_header_stamp():
    frame = make_frame(bin_properties=None)
    dgs = encode_frame_datagrams(frame)
    batch = batch_of(
        dgs, time_ns=np.arange(len(dgs)) + 50, header_stamp_ns=np.arange(len(dgs)) + 900
    )
    assembler = CubeAssembler()
    (got,) = assembler.feed(batch)
    assert got.time_ns == 50 and got.header_stamp_ns == 900
    assert got.bin_properties.range_per_bin_m == pytest.approx(
        DEFAULT_BIN_PROPERTIES.range_per_bin_m
    )
    assert got.bin_properties.speed_per_bin_mps == pytest.approx(
        DEFAULT_BIN_PROPERTIES.speed_per_bin_mps
    )


def test_excess_bytes_ignored_and_padding():
    frame = make_frame((2, 2, 3, 3))
    dgs = encode_frame_datagrams(frame, excess_bytes=5000, padding_bytes=9, datagram_size=200)
    out, _ = assemble(dgs)
    assert_same_frame(out[0], frame, time_ns=0, udp_port=55555)


def test_one_datagram_per_batch():
    frames = [make_frame((1, 2, 8, 8), seed=k, frame_counter=k, udp_port=55555) for k in range(3)]
    dgs = [d for f in stream(frames, datagram_size=120) for d in f]
    out, assembler = assemble(dgs, splits=range(1, len(dgs)))
    assert [f.frame_counter for f in out] == [0, 1, 2]
    for got, want in zip(out, frames, strict=True):
        assert np.array_equal(got.cube, want.cube)
    assert assembler.stats.frames_complete == 3


def test_stats_to_dict_and_scan_headers():
    frames = [make_frame(seed=k, frame_counter=k) for k in range(4)]
    dgs = [d for f in stream(frames, datagram_size=150) for d in f]
    batch = batch_of(dgs)
    assembler = CubeAssembler()
    assert len(assembler.feed(batch)) == 4
    stats = assembler.stats.to_dict()
    json.dumps(stats)
    port = stats["ports"]["55555"]
    assert port["datagrams"] == port["valid_datagrams"] == len(dgs)
    assert port["bad_datagrams"] == 0 and port["crc_errors"] == 0
    assert port["app_protocols"] == {"5": len(dgs)} and port["port_ids"] == {"5": 4, "63": 4}
    assert port["frames_complete"] == 4 and port["frames_incomplete"] == 0
    assert stats["totals"]["frames_complete"] == 4 and stats["totals"]["datagrams"] == len(dgs)
    assert scan_headers([batch]).to_dict() == stats
    assert scan_headers([batch_of(dgs[:10]), batch_of(dgs[10:])]).to_dict() == stats


def test_empty_batch():
    assert CubeAssembler().feed(batch_of([])) == []


def test_encoder_errors():
    frame = make_frame((1, 1, 2, 2))
    with pytest.raises(
        EncodeError, match=r"frame.cube is .*expected int16 \(chirp, rx, range, doppler, 2\)"
    ):
        encode_frame_datagrams(
            CubeFrame(cube=frame.cube.astype(np.int32), frame_counter=0, sensor_time=0, time_ns=0)
        )
    with pytest.raises(EncodeError, match=r"frame.cube is"):
        encode_frame_datagrams(
            CubeFrame(cube=frame.cube[..., 0], frame_counter=0, sensor_time=0, time_ns=0)
        )
    big = CubeFrame(
        cube=np.zeros((128, 1, 1, 1, 2), np.int16), frame_counter=0, sensor_time=0, time_ns=0
    )
    with pytest.raises(
        EncodeError, match=r"chirp types 128 does not fit the SMS stream; use 1..127"
    ):
        encode_frame_datagrams(big)
    with pytest.raises(EncodeError, match=r"datagram_size 90 does not fit"):
        encode_frame_datagrams(frame, datagram_size=90)
    with pytest.raises(EncodeError, match=r"padding_bytes 200"):
        encode_frame_datagrams(frame, padding_bytes=200)
    with pytest.raises(EncodeError, match=r"message_counter 65536"):
        encode_frame_datagrams(frame, message_counter=65536)
    with pytest.raises(EncodeError, match=r"axis_order \('chirp', 'rx'\) must be a permutation"):
        encode_frame_datagrams(frame, axis_order=("chirp", "rx"))
    bad = make_frame((1, 1, 2, 2), frame_counter=-1)
    with pytest.raises(EncodeError, match=r"frame_counter -1"):
        encode_frame_datagrams(bad)


def test_assembler_option_error():
    with pytest.raises(ValueError, match=r"reorder_window_frames -1 must be >= 0"):
        CubeAssembler(reorder_window_frames=-1)
