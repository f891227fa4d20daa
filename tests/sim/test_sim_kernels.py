"""Simulator kernels: closed-form window responses, numba kernels vs numpy twins."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rdbev_data.sim._kernels import (
    ResponseTable,
    accumulate_patches,
    floor_fraction,
    hann_response,
    patch_half_widths,
    patch_layout,
    quantize_cube,
)

from .reference import accumulate_patches_reference, quantize_cube_reference


@pytest.mark.parametrize("n", [32, 128, 256])
@pytest.mark.parametrize("x", [0.0, 3.25, 17.5, 31.9375])
def test_hann_response_is_the_fft_of_a_windowed_tone(n: int, x: float) -> None:
    t = np.arange(n)
    window = 0.5 - 0.5 * np.cos(2 * np.pi * t / n)  # periodic Hann
    spectrum = np.fft.fft(window * np.exp(2j * np.pi * x * t / n)) / window.sum()
    expected = hann_response(x - np.arange(n), n)
    assert np.allclose(spectrum, expected, atol=1e-12)


def test_response_peak_and_mainlobe() -> None:
    assert hann_response(np.array([0.0]), 256)[0] == pytest.approx(1.0)
    assert abs(hann_response(np.array([1.0]), 256)[0]) == pytest.approx(0.5, abs=1e-3)
    assert np.abs(hann_response(np.arange(2, 120).astype(float), 256)).max() < 1e-12  # exact zeros


def test_envelope_bounds_what_a_patch_leaves_out() -> None:
    table = ResponseTable.build(128, 65, 8)
    mag = np.hypot(table.re, table.im)  # (fraction, offset)
    for k in (0, 3, 10, 40):
        offsets = np.arange(-table.half, table.half + 1)
        outside = (offsets < -k) | (offsets > k + 1)
        assert mag[:, outside].max() <= table.envelope[k] + 1e-7
    widths = patch_half_widths(np.array([0.0, 1.0, 1e4]), table, tolerance=0.1, max_half=64)
    assert widths[0] == 0 and widths[0] <= widths[1] <= widths[2] <= 64
    assert table.envelope[widths[2]] * 1e4 <= 0.1 or widths[2] == 64


def test_floor_fraction_rounds_to_the_sub_bin() -> None:
    floor, frac = floor_fraction(np.array([0.0, 1.49, 2.999, -0.25]), 4)
    assert floor.tolist() == [0, 1, 3, -1] and frac.tolist() == [0, 2, 0, 3]


def _patch_inputs(rng: np.random.Generator, n_ch: int, n_r: int, n_d: int, n_s: int):
    """Random weights and patches (some clipped at the cube's range edges, some covering
    every Doppler bin): the arguments of accumulate_patches after the cube planes."""
    table_r = ResponseTable.build(2 * n_r, n_r + 8, 4)
    table_d = ResponseTable.build(n_d, n_d // 2 + 1, 4)
    x = rng.uniform(-1.0, n_r + 1.0, n_s)
    y = rng.uniform(0.0, n_d, n_s)
    k_r = rng.integers(0, n_r, n_s)
    k_d = rng.integers(0, n_d // 2 + 1, n_s)
    layout = patch_layout(x, y, k_r, k_d, (n_r, n_d), 4)
    w_re = rng.normal(0, 100, (n_ch, n_s)).astype(np.float32)
    w_im = rng.normal(0, 100, (n_ch, n_s)).astype(np.float32)
    tables = (table_r.re, table_r.im, table_r.half, table_d.re, table_d.im, table_d.half)
    return (w_re, w_im, *layout, *tables)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), n_s=st.integers(0, 40), n_d=st.sampled_from([8, 16, 33]))
def test_accumulate_patches_matches_numpy_exactly(seed: int, n_s: int, n_d: int) -> None:
    rng = np.random.default_rng(seed)
    n_ch, n_r = 3, 24
    args = _patch_inputs(rng, n_ch, n_r, n_d, n_s)
    fast = [np.zeros((n_ch, n_r, n_d), np.float32) for _ in range(2)]
    slow = [np.zeros((n_ch, n_r, n_d), np.float32) for _ in range(2)]
    accumulate_patches(*fast, *args)
    accumulate_patches_reference(*slow, *args)
    assert np.array_equal(fast[0], slow[0]) and np.array_equal(fast[1], slow[1])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), scale=st.sampled_from([0.0, 1.5, 4000.0]))
def test_quantize_cube_matches_numpy_exactly(seed: int, scale: float) -> None:
    rng = np.random.default_rng(seed)
    shape = (2, 5, 7)
    re, im = (rng.normal(0, 20000, shape).astype(np.float32) for _ in range(2))
    re[0, 0, 0] = 32767.4  # rounds down to the limit: not clipped
    n_re, n_im = (rng.standard_normal(shape, dtype=np.float32) for _ in range(2))
    out_fast = np.empty((*shape, 2), np.int16)
    out_slow = np.empty((*shape, 2), np.int16)
    got = quantize_cube(re, im, n_re, n_im, scale, 32767, out_fast)
    want = quantize_cube_reference(re, im, n_re, n_im, scale, 32767, out_slow)
    assert np.array_equal(out_fast, out_slow)
    assert got[0] == want[0] and got[1] == want[1]
    assert np.abs(out_fast.astype(np.int32)).max() <= 32767
