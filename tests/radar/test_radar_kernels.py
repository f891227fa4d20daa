"""Numba kernels against their plain-Python references, exactly."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from radar_testutil import crc16_bitwise, fill_ranges_reference, scatter_copy_reference

from rdbev_data.radar import crc16_batch, crc16_ccitt_false
from rdbev_data.radar._crc import CRC16_TABLE
from rdbev_data.radar._kernels import fill_ranges, scatter_copy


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
