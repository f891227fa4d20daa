"""Range-Doppler responses of point scatterers: window tables and the accumulation kernel.

A scatterer at fractional range bin x and Doppler bin y contributes to every cell
(r, d) of every channel k ``w[k] * K_range(x - r) * K_doppler(y - d)``, where K is the
DFT response of a Hann-windowed complex tone (normalised to 1 at the peak).  K is
tabulated on ``oversample`` fractional positions per bin, so a scatterer is placed to
1/oversample of a bin.  Far sidelobes are cut where they fall below a tolerance set
from the noise floor (:func:`patch_half_widths`), which keeps strong targets' sidelobes
over the whole cube and weak clutter's responses small.

:func:`accumulate_patches` (numba) does the same float32 operations in the same order
as its plain-numpy twin in the tests (``tests/sim/reference.py``), so their results
are identical.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

__all__ = [
    "PatchLayout",
    "ResponseTable",
    "accumulate_patches",
    "floor_fraction",
    "hann_response",
    "patch_half_widths",
    "patch_layout",
    "quantize_cube",
]


def hann_response(delta: np.ndarray, n_samples: int) -> np.ndarray:
    """complex128 DFT response at bin offsets ``delta`` (tone bin - output bin) of
    ``n_samples`` samples of a tone under a periodic Hann window, 1 at delta = 0.

    With D(x) = sum_n exp(j 2 pi x n / N) = exp(j pi x (N-1)/N) sin(pi x) / sin(pi x / N),
    the response is (D(x)/2 - D(x-1)/4 - D(x+1)/4) / (N/2).
    """
    n = n_samples
    x = (np.asarray(delta, np.float64) + n / 2) % n - n / 2  # periodic in n: reduce

    def dirichlet(v: np.ndarray) -> np.ndarray:
        v = (v + n / 2) % n - n / 2
        return np.exp(1j * np.pi * v * (n - 1) / n) * n * np.sinc(v) / np.sinc(v / n)

    return (0.5 * dirichlet(x) - 0.25 * dirichlet(x - 1) - 0.25 * dirichlet(x + 1)) / (n / 2)


@dataclass(frozen=True)
class ResponseTable:
    """Tabulated response of one axis.

    ``values[q, m]`` (complex64 split in float32 ``re``/``im``) is the response at bin
    offset ``q / oversample - (m - half)`` (m = 0..2 half): fractional part q/oversample,
    integer offset (output bin - floor(x)) = m - half.  ``envelope[K]`` is the largest
    magnitude outside the patch of half-width K, i.e. at integer offsets < -K or > K + 1.
    """

    re: np.ndarray
    im: np.ndarray
    half: int
    oversample: int
    envelope: np.ndarray

    @staticmethod
    def build(n_samples: int, half: int, oversample: int) -> ResponseTable:
        q = np.arange(oversample)[:, None] / oversample
        offsets = np.arange(-half, half + 1)[None, :]
        values = hann_response(q - offsets, n_samples).astype(np.complex64)
        mag = np.abs(values).max(0)  # by integer offset m
        envelope = np.zeros(half + 2)
        for k in range(half + 1):
            outside = np.concatenate([mag[: max(half - k, 0)], mag[half + k + 2 :]])
            envelope[k] = outside.max() if outside.size else 0.0
        return ResponseTable(values.real.copy(), values.imag.copy(), half, oversample, envelope)


def patch_half_widths(
    amplitude: np.ndarray, table: ResponseTable, tolerance: float, max_half: int
) -> np.ndarray:
    """int64 half-width per scatterer: the smallest K <= max_half with
    ``amplitude * envelope[K] <= tolerance``."""
    env = table.envelope[: max_half + 1]
    with np.errstate(divide="ignore"):
        limit = tolerance / np.asarray(amplitude, np.float64)
    # envelope is non-increasing in K: the first K whose envelope is within the limit.
    return np.minimum(np.searchsorted(-env, -limit, side="left"), max_half).astype(np.int64)


@numba.njit(cache=True, nogil=True)
def accumulate_patches(
    cube_re,
    cube_im,
    w_re,
    w_im,
    r_floor,
    r_frac,
    r_lo,
    r_hi,
    d_floor,
    d_frac,
    d_lo,
    d_n,
    tr_re,
    tr_im,
    tr_half,
    td_re,
    td_im,
    td_half,
):
    """Add each scatterer's patch to the float32 cube planes (n_ch, R, D), in place.

    Scatterer s covers range bins r_lo[s] <= r < r_hi[s] and the d_n[s] Doppler bins
    (d_floor[s] + o) mod D for o = d_lo[s] .. d_lo[s] + d_n[s] - 1 (d_n <= D).  Weights
    w (n_ch, S) float32; tables indexed [fraction, offset + half].
    """
    n_ch, _, n_d = cube_re.shape
    kd_re = np.empty(n_d, np.float32)
    kd_im = np.empty(n_d, np.float32)
    cols = np.empty(n_d, np.int64)
    for s in range(w_re.shape[1]):
        nd = d_n[s]
        for j in range(nd):
            o = d_lo[s] + j
            kd_re[j] = td_re[d_frac[s], o + td_half]
            kd_im[j] = td_im[d_frac[s], o + td_half]
            cols[j] = (d_floor[s] + o) % n_d
        for k in range(n_ch):
            wr = w_re[k, s]
            wi = w_im[k, s]
            for r in range(r_lo[s], r_hi[s]):
                m = r - r_floor[s] + tr_half
                kr = tr_re[r_frac[s], m]
                ki = tr_im[r_frac[s], m]
                ar = wr * kr - wi * ki
                ai = wr * ki + wi * kr
                for j in range(nd):
                    c = cols[j]
                    cube_re[k, r, c] += ar * kd_re[j] - ai * kd_im[j]
                    cube_im[k, r, c] += ar * kd_im[j] + ai * kd_re[j]


def floor_fraction(x: np.ndarray, oversample: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer part and fractional index (0..oversample-1) of positions, rounded to the
    nearest 1/oversample."""
    scaled = np.rint(np.asarray(x, np.float64) * oversample).astype(np.int64)
    return scaled // oversample, scaled % oversample


class PatchLayout(NamedTuple):
    """Where each scatterer's patch lies in the (R, D) plane: the arguments of
    :func:`accumulate_patches` between the weights and the tables, int64 (S,) each, in
    its order (``accumulate_patches(re, im, w_re, w_im, *layout, ...)``)."""

    r_floor: np.ndarray
    r_frac: np.ndarray
    r_lo: np.ndarray
    r_hi: np.ndarray
    d_floor: np.ndarray
    d_frac: np.ndarray
    d_lo: np.ndarray
    d_n: np.ndarray


def patch_layout(
    range_bin: np.ndarray,
    doppler_bin: np.ndarray,
    half_range: np.ndarray,
    half_doppler: np.ndarray,
    shape: tuple[int, int],
    oversample: int,
) -> PatchLayout:
    """The :class:`PatchLayout` of scatterers at fractional bins ``range_bin`` and
    ``doppler_bin`` (S,) with patch half-widths ``half_range``, ``half_doppler`` (S,) on
    an (R, D) ``shape``: range bins clipped to the cube, Doppler bins wrapped (a patch
    of 2 K + 2 bins, or all D bins when it would be wider)."""
    n_range, n_doppler = shape
    r_floor, r_frac = floor_fraction(range_bin, oversample)
    d_floor, d_frac = floor_fraction(doppler_bin, oversample)
    d_floor %= n_doppler
    r_lo = np.maximum(r_floor - half_range, 0)
    r_hi = np.minimum(r_floor + half_range + 2, n_range)
    d_n = np.minimum(2 * half_doppler + 2, n_doppler)
    d_lo = np.where(2 * half_doppler + 2 > n_doppler, -(n_doppler // 2), -half_doppler)
    return PatchLayout(r_floor, r_frac, r_lo, r_hi, d_floor, d_frac, d_lo, d_n)


@numba.njit(cache=True, nogil=True)
def quantize_cube(re, im, noise_re, noise_im, noise_scale, limit, out):
    """out[..., 0] = round(re + noise_scale * noise_re), out[..., 1] likewise for im,
    clipped to +-limit, as int16 into ``out`` (n_ch, R, D, 2).  Inputs float32
    (n_ch, R, D).  Returns (values clipped, largest absolute value before clipping)."""
    n_ch, n_r, n_d = re.shape
    clipped = 0
    largest = 0.0
    scale = np.float32(noise_scale)
    lim = np.float32(limit)
    for k in range(n_ch):
        for r in range(n_r):
            for d in range(n_d):
                for part in range(2):
                    if part == 0:
                        v = np.rint(re[k, r, d] + scale * noise_re[k, r, d])
                    else:
                        v = np.rint(im[k, r, d] + scale * noise_im[k, r, d])
                    a = abs(v)
                    if a > largest:
                        largest = a
                    if a > lim:
                        clipped += 1
                        v = lim if v > 0 else -lim
                    out[k, r, d, part] = np.int16(v)
    return clipped, largest
