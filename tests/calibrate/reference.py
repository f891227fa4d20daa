"""Plain-numpy twin of the numba kernel of ``rdbev calibrate``
(``rdbev_data/calibrate/_kernels.py``)."""

from __future__ import annotations

import math

import numpy as np


def pose_agreement_reference(xy, frame, weight, maps, yaw, x, y, gate, u0, du):  # type: ignore[no-untyped-def]
    """The mount search's agreement (``rdbev_data/calibrate/_kernels.py``) in plain numpy:
    the definition the numba kernel must match."""
    dx, dy = xy[:, 0] - x, xy[:, 1] - y
    forward = math.cos(yaw) * dx + math.sin(yaw) * dy
    left = -math.sin(yaw) * dx + math.cos(yaw) * dy
    r = np.hypot(forward, left)
    fr = r / gate
    fk = (left / np.where(r > 0, r, 1.0) - u0) / du
    n_r, n_k = maps.shape[1:]
    ok = (forward > 0) & (fr <= n_r - 1) & (fk >= 0) & (fk <= n_k - 1)
    r0 = np.minimum(fr[ok].astype(int), n_r - 2)
    k0 = np.minimum(fk[ok].astype(int), n_k - 2)
    wr, wk = fr[ok] - r0, fk[ok] - k0
    m = maps[frame[ok]]
    rows = np.arange(len(r0))
    top = m[rows, r0, k0] * (1 - wk) + m[rows, r0, k0 + 1] * wk
    bottom = m[rows, r0 + 1, k0] * (1 - wk) + m[rows, r0 + 1, k0 + 1] * wk
    return float((weight[ok] * (top * (1 - wr) + bottom * wr)).sum())
