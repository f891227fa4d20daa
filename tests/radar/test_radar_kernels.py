"""Numba kernels against their plain-Python references, exactly."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from rdbev_data.radar import crc16_batch, crc16_ccitt_false, decode_cube_bytes
from rdbev_data.radar._crc import CRC16_TABLE
from rdbev_data.radar._cube import wire_layout
from rdbev_data.radar._encode import dense_cube_header
from rdbev_data.radar._kernels import decode_pieces, fill_ranges, scatter_copy

from .reference import crc16_bitwise, fill_ranges_reference, scatter_copy_reference


def test_crc_check_value():
    # The catalogued check value of CRC-16/CCITT-FALSE.
    assert crc16_bitwise(b"123456789") == 0x29B1
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    data = np.frombuffer(b"123456789", dtype=np.uint8)
    assert crc16_batch(data, np.array([0]), np.array([9])).tolist() == [0x29B1]


def test_crc_of_nothing_is_init():
    assert crc16_ccitt_false(b"") == 0xFFFF
    assert crc16_batch(
        np.zeros(0, np.uint8), np.zeros(1, np.int64), np.zeros(1, np.int64)
    ).tolist() == [0xFFFF]


def test_crc_table_matches_bitwise():
    for byte in (0, 1, 0x80, 0xFF, 0x7E):
        # the table entry of b is the CRC register after shifting b through from 0
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
        assert int(CRC16_TABLE[byte]) == crc


@settings(max_examples=50, deadline=None)
@given(st.lists(st.binary(max_size=40), min_size=1, max_size=12))
def test_crc_batch_matches_references(chunks):
    data = np.frombuffer(b"".join(chunks) or b"\0", dtype=np.uint8)
    lengths = np.array([len(c) for c in chunks], dtype=np.int64)
    starts = np.concatenate(([0], np.cumsum(lengths)[:-1])).astype(np.int64)
    got = crc16_batch(data, starts, lengths).tolist()
    assert got == [crc16_bitwise(c) for c in chunks]
    assert got == [crc16_ccitt_false(c) for c in chunks]


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 64),
    st.integers(1, 64),
    st.lists(st.tuples(st.integers(0, 63), st.integers(0, 80), st.integers(-5, 70)), max_size=10),
)
def test_scatter_copy_matches_reference(src_size, dst_size, pieces):
    rng = np.random.default_rng(src_size * 131 + dst_size)
    src = rng.integers(0, 256, src_size, dtype=np.uint8)
    pieces = [
        (min(s, src_size - 1), min(n, src_size - min(s, src_size - 1)), d) for s, n, d in pieces
    ]
    s = np.array([p[0] for p in pieces], dtype=np.int64)
    n = np.array([p[1] for p in pieces], dtype=np.int64)
    d = np.array([p[2] for p in pieces], dtype=np.int64)
    got = np.full(dst_size, 7, dtype=np.uint8)
    want = got.copy()
    assert scatter_copy(src, s, n, got, d) == scatter_copy_reference(src, s, n, want, d)
    assert np.array_equal(got, want)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 64), st.lists(st.tuples(st.integers(-10, 70), st.integers(0, 40)), max_size=10)
)
def test_fill_ranges_matches_reference(size, ranges):
    start = np.array([r[0] for r in ranges], dtype=np.int64)
    length = np.array([r[1] for r in ranges], dtype=np.int64)
    got = np.ones(size, dtype=np.uint8)
    want = got.copy()
    fill_ranges(got, start, length, np.uint8(0))
    fill_ranges_reference(want, start, length, 0)
    assert np.array_equal(got, want)


@settings(max_examples=80, deadline=None)
@given(
    shape=st.tuples(st.integers(1, 3), st.integers(1, 3), st.integers(1, 4), st.integers(1, 5)),
    order=st.permutations(range(4)),
    real_first=st.booleans(),
    big_endian=st.booleans(),
    consistent=st.booleans(),
    cuts=st.lists(st.integers(0, 200), max_size=6),
    excess=st.integers(0, 3),
    seed=st.integers(0, 1000),
)
def test_decode_pieces_matches_frame_buffer_reference(
    shape, order, real_first, big_endian, consistent, cuts, excess, seed
):
    """One pass from pieces into the cube == copy into a frame buffer, then numpy decode."""
    n_chirp, n_rx, n_range, n_doppler = shape
    names = [("chirp", "rx", "range", "doppler")[a] for a in order]
    header = dense_cube_header(shape, names, real_first, first_range_gate=0)
    if not consistent:
        header = dataclasses.replace(header, chirp_stride=-999)
    volume = 4 * header.n_elements
    rng = np.random.default_rng(seed)
    wire = rng.integers(0, 256, volume + 4 * excess, dtype=np.uint8)
    # element-aligned pieces, stored shuffled in a source buffer with junk between
    bounds = sorted({0, volume + 4 * excess, *(4 * min(c, (volume // 4) + excess) for c in cuts)})
    pieces = list(zip(bounds[:-1], bounds[1:], strict=True))
    rng.shuffle(pieces)
    src, src_start, length, dst_start, pos = [], [], [], [], 0
    for a, b in pieces:
        junk = rng.integers(0, 256, 3, dtype=np.uint8)
        src += [junk, wire[a:b]]
        src_start.append(pos + 3)
        length.append(b - a)
        dst_start.append(a)
        pos += 3 + b - a
    src = np.concatenate(src)
    args = [np.array(v, dtype=np.int64) for v in (src_start, length, dst_start)]

    raw = np.zeros(volume, dtype=np.uint8)
    scatter_copy_reference(src, *args[:2], raw, args[2])
    want, want_provenance = decode_cube_bytes(raw, header, little_endian=not big_endian)

    dims, out_strides, real, imag, provenance = wire_layout(header)
    got = np.full((n_chirp, n_rx, n_range, n_doppler, 2), 7, dtype=np.int16)
    decode_pieces(src, *args, got.reshape(-1, 2), dims, out_strides, real, imag, big_endian)
    assert (
        provenance
        == want_provenance
        == ("strides" if consistent or n_chirp == 1 else "fallback-order")
    )
    assert np.array_equal(got, want)
