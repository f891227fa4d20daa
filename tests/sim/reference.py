"""Plain-numpy twins of the simulator's numba kernels (``rdbev_data/sim/_kernels.py``):
the same float32 operations, so the kernels must match them exactly."""

from __future__ import annotations

import numpy as np


def accumulate_patches_reference(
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
) -> None:
    """Plain-numpy twin of :func:`rdbev_data.sim._kernels.accumulate_patches` (same float32 operations)."""
    n_d = cube_re.shape[2]
    for s in range(w_re.shape[1]):
        offs = np.arange(d_lo[s], d_lo[s] + d_n[s])
        kd_re = td_re[d_frac[s], offs + td_half]
        kd_im = td_im[d_frac[s], offs + td_half]
        cols = (d_floor[s] + offs) % n_d
        rows = np.arange(r_lo[s], r_hi[s])
        m = rows - r_floor[s] + tr_half
        kr, ki = tr_re[r_frac[s], m], tr_im[r_frac[s], m]
        wr, wi = w_re[:, s][:, None], w_im[:, s][:, None]
        ar = wr * kr - wi * ki  # (n_ch, nr)
        ai = wr * ki + wi * kr
        ar, ai = ar[:, :, None], ai[:, :, None]
        idx = (slice(None), rows[:, None], cols[None, :])
        cube_re[idx] += ar * kd_re - ai * kd_im
        cube_im[idx] += ar * kd_im + ai * kd_re


def quantize_cube_reference(re, im, noise_re, noise_im, noise_scale, limit, out):
    """Plain-numpy twin of :func:`rdbev_data.sim._kernels.quantize_cube`."""
    scale = np.float32(noise_scale)
    values = np.stack([np.rint(re + scale * noise_re), np.rint(im + scale * noise_im)], -1)
    a = np.abs(values)
    clipped = int(np.count_nonzero(a > np.float32(limit)))
    largest = float(a.max()) if a.size else 0.0
    out[...] = np.clip(values, -limit, limit).astype(np.int16)
    return clipped, largest
