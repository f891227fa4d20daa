"""Numba kernel of the mount search: radar maps sampled at LiDAR cells for one pose.

Hand-written because the search evaluates it a few hundred times over millions of
cells, which in numpy means a dozen temporary arrays per evaluation; the test suite
holds a plain-numpy reference that it must match.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["pose_agreement"]


@numba.njit(cache=True, nogil=True)
def pose_agreement(
    cells_xy: np.ndarray,
    frame: np.ndarray,
    weight: np.ndarray,
    maps: np.ndarray,
    yaw_rad: float,
    x_m: float,
    y_m: float,
    range_gate_m: float,
    u0: float,
    du: float,
) -> float:
    """sum_i weight[i] * maps[frame[i]] at cell i seen from a radar at (x_m, y_m) turned
    by yaw_rad (LiDAR frame).

    ``cells_xy`` float64 (N, 2) cell centres (LiDAR frame), ``frame`` int64 (N,) the map
    of each, ``weight`` float64 (N,), ``maps`` float32 (F, R, K) over range gates
    ``r * range_gate_m`` and direction sines ``u0 + k du`` (u = sin(azimuth), positive
    left).  A cell is read at its fractional (range gate, sine index) by bilinear
    interpolation; cells behind the radar or outside the map add nothing."""
    n_range = maps.shape[1]
    n_sines = maps.shape[2]
    c = np.cos(yaw_rad)
    s = np.sin(yaw_rad)
    total = 0.0
    for i in range(cells_xy.shape[0]):
        dx = cells_xy[i, 0] - x_m
        dy = cells_xy[i, 1] - y_m
        forward = c * dx + s * dy
        left = -s * dx + c * dy
        if forward <= 0.0:
            continue
        r = np.sqrt(forward * forward + left * left)
        fr = r / range_gate_m
        fk = (left / r - u0) / du
        if fr < 0.0 or fk < 0.0 or fr > n_range - 1 or fk > n_sines - 1:
            continue
        r0 = min(int(fr), n_range - 2)
        k0 = min(int(fk), n_sines - 2)
        wr = fr - r0
        wk = fk - k0
        m = maps[frame[i]]
        top = m[r0, k0] * (1.0 - wk) + m[r0, k0 + 1] * wk
        bottom = m[r0 + 1, k0] * (1.0 - wk) + m[r0 + 1, k0 + 1] * wk
        total += weight[i] * (top * (1.0 - wr) + bottom * wr)
    return total
