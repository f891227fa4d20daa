"""Column meanings of decoded LiDAR points and the non-finite filter every decoder uses."""

from __future__ import annotations

import enum

import numpy as np

from ..records import LidarFrame

__all__ = ["PointColumn", "empty_points", "make_frame"]


class PointColumn(enum.IntEnum):
    """Columns of ``LidarFrame.points`` (float32, (N, 4), LiDAR frame)."""

    x = 0
    y = 1
    z = 2
    intensity = 3


N_COLUMNS = len(PointColumn)


def empty_points() -> np.ndarray:
    return np.empty((0, N_COLUMNS), dtype=np.float32)


def make_frame(points: np.ndarray, time_ns: int, header_stamp_ns: int) -> LidarFrame:
    """Wrap float32 (N, 4) points, dropping (and counting) every point with a non-finite
    value in any column: drivers mark missing returns with NaN, and overflowing float64
    inputs become inf when cast to float32."""
    dropped = 0
    # The whole-array test is ~20x faster than a per-row reduction, and clouds are
    # usually dense; rows are only examined when something is not finite.
    if not np.isfinite(points).all():
        finite_values = np.isfinite(points)
        finite = np.logical_and.reduce([finite_values[:, column] for column in PointColumn])
        dropped = points.shape[0] - int(np.count_nonzero(finite))
        points = points[finite]
    return LidarFrame(
        points=points,
        time_ns=int(time_ns),
        header_stamp_ns=header_stamp_ns,
        dropped_nonfinite=dropped,
    )
