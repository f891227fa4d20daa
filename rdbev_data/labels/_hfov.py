"""The radar's horizontal field of view in the LiDAR BEV grid.

A cell is inside the HFOV when its centre, seen from the radar position ``(x_m, y_m)``
of the rig extrinsics (LiDAR frame), lies in front of the radar (positive along the
radar's boresight) and at an azimuth within ``+-hfov_deg / 2`` of the radar's yaw.
Roll, pitch and height are ignored (the grid is a ground-plane projection) and the
range is not limited: the grid (60 m) ends before the radar's range does.

These are computed once per grid and rig in numpy; they are not per-frame work.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import GridSpec, RadarConfig
from ._kernels import BinTable

__all__ = ["hfov_arc", "hfov_mask", "radar_polar_grid"]


def _cell_centres(grid: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    height, width = grid.shape
    x_m = grid.x_min_m + (np.arange(height, dtype=np.float64) + 0.5) * grid.res_m
    y_m = grid.y_min_m + (np.arange(width, dtype=np.float64) + 0.5) * grid.res_m
    return x_m, y_m


def _radar_frame(grid: GridSpec, radar: RadarConfig) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres in the radar's 2D frame: (forward, left), each float64 (H, W)."""
    x_m, y_m = _cell_centres(grid)
    dx = x_m[:, None] - radar.x_m
    dy = y_m[None, :] - radar.y_m
    yaw = math.radians(radar.yaw_deg)
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    forward = cos_yaw * dx + sin_yaw * dy
    left = -sin_yaw * dx + cos_yaw * dy
    return forward, left


def radar_polar_grid(grid: GridSpec, radar: RadarConfig) -> tuple[np.ndarray, np.ndarray]:
    """Each cell centre's 2D distance from the radar and azimuth from its boresight.

    Returns ``(range_m, azimuth_deg)``, float64 (H, W); azimuth in (-180, 180],
    positive to the radar's left.  The evaluator's range and angle bands use these.
    """
    forward, left = _radar_frame(grid, radar)
    return np.hypot(forward, left), np.degrees(np.arctan2(left, forward))


def hfov_mask(grid: GridSpec, radar: RadarConfig) -> np.ndarray:
    """bool (H, W): cell centre in front of the radar and within +-hfov_deg / 2."""
    forward, left = _radar_frame(grid, radar)
    azimuth_deg = np.degrees(np.arctan2(left, forward))
    mask: np.ndarray = (forward > 0.0) & (np.abs(azimuth_deg) <= radar.hfov_deg / 2.0)
    return mask


def hfov_arc(grid: GridSpec, mask: np.ndarray, table: BinTable) -> tuple[int, int] | None:
    """The azimuth bins (seen from the LiDAR origin) that can affect an HFOV cell.

    A bin matters when its wedge meets a cell of ``mask``: only then can one of its
    returns lie in that cell or its ray cross it.  Returns ``(first, last)``, an arc of
    bins (inclusive, may wrap through 0) narrower than 180 deg that holds every such
    bin, widened by one bin on each side against rounding; ``None`` when no such arc
    exists (a cell holds the origin, or the bins span half the circle or more), in which
    case every bin is used.  Skipping the other bins changes no state: outside the HFOV
    the state is 0 whatever the LiDAR saw.
    """
    rows, cols = np.nonzero(mask)
    n_bins = table.n_bins
    if rows.size == 0:
        return None
    res = grid.res_m
    x0 = grid.x_min_m + rows * res
    y0 = grid.y_min_m + cols * res
    x1, y1 = x0 + res, y0 + res
    if np.any((x0 <= 0.0) & (x1 >= 0.0) & (y0 <= 0.0) & (y1 >= 0.0)):
        return None
    # Corner azimuths relative to the cell centre's: a cell off the origin spans < 180 deg.
    centre = np.arctan2(y0 + res / 2, x0 + res / 2)
    offsets = [
        np.angle(np.exp(1j * (np.arctan2(cy, cx) - centre)))
        for cx, cy in ((x0, y0), (x1, y0), (x0, y1), (x1, y1))
    ]
    lo = centre + np.min(offsets, axis=0)
    hi = centre + np.max(offsets, axis=0)
    bin_rad = 2 * math.pi / n_bins
    # Bin runs on the unwrapped circle [-n, 2n) as +1/-1 steps, then folded onto [0, n).
    first = np.floor(lo / bin_rad).astype(np.int64) - 1 + n_bins
    stop = np.floor(hi / bin_rad).astype(np.int64) + 2 + n_bins
    if np.any(stop - first >= n_bins):
        return None
    steps = np.zeros(3 * n_bins + 1, np.int64)
    np.add.at(steps, first, 1)
    np.add.at(steps, stop, -1)
    depth = np.cumsum(steps[: 3 * n_bins]).reshape(3, n_bins).sum(axis=0)
    used = depth > 0
    if used.all():
        return None
    # The arc is the complement of the longest circular run of unused bins: rotate so
    # that the sequence starts on a used bin, then find the longest run of unused ones.
    start = int(np.argmax(used))
    rotated = np.roll(~used, -start)
    edges = np.diff(np.concatenate([[0], rotated.astype(np.int8), [0]]))
    run_starts = np.nonzero(edges == 1)[0]
    run_lengths = np.nonzero(edges == -1)[0] - run_starts
    longest = int(np.argmax(run_lengths))
    arc_len = n_bins - int(run_lengths[longest])
    arc_first = (start + int(run_starts[longest] + run_lengths[longest])) % n_bins
    if 2 * arc_len >= n_bins:
        return None
    return arc_first, (arc_first + arc_len - 1) % n_bins
