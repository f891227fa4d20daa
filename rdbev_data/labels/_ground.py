"""Ground removal: which LiDAR returns are ground.

Both methods reduce to one rule, ``a x + b y + c z + d < threshold`` with the unit
normal ``(a, b, c)`` pointing up, so one kernel serves both:

- ``"height"`` (default, the paper's method): ``(0, 0, 1, 0)`` with threshold
  ``ground_z_m``: a return below ``ground_z_m`` in the LiDAR frame is ground.
- ``"plane"``: a plane fitted by RANSAC (:func:`fit_ground_plane`, fixed seed) with
  threshold ``plane_distance_m``: a return less than ``plane_distance_m`` above the
  plane is ground.  Returns *below* the plane count as ground too (kerb drops, multipath
  echoes under the road), as they do with the height rule; they occlude nothing.
  Only planes within :data:`MAX_PLANE_TILT_DEG` of horizontal are candidates (a wall is
  not the road); when none fits, the frame falls back to the height rule and
  :attr:`GroundModel.method` says ``"height-fallback"`` so the caller counts it.

The RANSAC is a small numba kernel rather than open3d's ``segment_plane``: open3d runs
its iterations on several threads and, even with its global seed set, returned
different planes for the same cloud from one run to the next in our tests; labels must
be reproducible bit for bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..config import LabelConfig

__all__ = [
    "MAX_PLANE_TILT_DEG",
    "GroundModel",
    "fit_ground_plane",
    "ground_mask",
    "ground_model",
]

MAX_PLANE_TILT_DEG = 30.0
# RANSAC on every return of a 209k-point scan costs ~0.1 s per frame; a strided subset
# of this size finds the same road plane in a few ms, and the rule is then applied to
# every return.  The stride is deterministic, so no extra randomness enters.
_FIT_MAX_POINTS = 20_000
_FIT_ITERATIONS = 200
_FIT_SEED = 0
# The fit sees only the low part of the cloud (within 1 m of its 2nd-percentile height),
# so a larger flat surface higher up (car roofs, a loading dock) cannot win over the road.
_FIT_LOW_QUANTILE = 0.02
_FIT_BAND_M = 1.0
# A road plane's inliers spread at least this much (standard deviation) both ways.
_MIN_SPREAD_M = 1.0


class GroundModel(NamedTuple):
    """Ground rule of one frame: ``plane`` float64 (4,) ``(a, b, c, d)``, ``threshold_m``,
    ``method`` (``"height"``, ``"plane"`` or ``"height-fallback"``)."""

    plane: np.ndarray
    threshold_m: float
    method: str


_HEIGHT_PLANE = np.array([0.0, 0.0, 1.0, 0.0])
_HEIGHT_PLANE.setflags(write=False)


@njit(cache=True, error_model="numpy")
def ground_mask(points: np.ndarray, plane: np.ndarray, threshold: float) -> np.ndarray:
    """bool (N,): ``plane . (x, y, z, 1) < threshold`` for each return of ``points``
    float (N, >=3); non-finite returns are not ground (the label kernels ignore them)."""
    n = points.shape[0]
    out = np.zeros(n, np.bool_)
    pa = plane[0]
    pb = plane[1]
    pc = plane[2]
    pd = plane[3]
    for p in range(n):
        x = np.float64(points[p, 0])
        y = np.float64(points[p, 1])
        z = np.float64(points[p, 2])
        out[p] = pa * x + pb * y + pc * z + pd < threshold
    return out


@njit(cache=True, error_model="numpy")
def _ransac_plane(
    xyz: np.ndarray, triplets: np.ndarray, distance_m: float, min_normal_z: float
) -> tuple[np.ndarray, int]:
    """Best plane (a, b, c, d), unit normal with c >= min_normal_z, over the candidate
    ``triplets`` int64 (T, 3) of ``xyz`` float64 (M, 3); inliers within ``distance_m``.
    Ties keep the earlier triplet.  Returns the plane and its inlier count (0: none)."""
    best = np.zeros(4)
    best_count = 0
    for t in range(triplets.shape[0]):
        a = triplets[t, 0]
        b = triplets[t, 1]
        c = triplets[t, 2]
        ux = xyz[b, 0] - xyz[a, 0]
        uy = xyz[b, 1] - xyz[a, 1]
        uz = xyz[b, 2] - xyz[a, 2]
        vx = xyz[c, 0] - xyz[a, 0]
        vy = xyz[c, 1] - xyz[a, 1]
        vz = xyz[c, 2] - xyz[a, 2]
        nx = uy * vz - uz * vy
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        if norm < 1e-9:
            continue
        if nz < 0.0:
            norm = -norm
        nx /= norm
        ny /= norm
        nz /= norm
        if nz < min_normal_z:
            continue
        d = -(nx * xyz[a, 0] + ny * xyz[a, 1] + nz * xyz[a, 2])
        count = 0
        for p in range(xyz.shape[0]):
            count += abs(nx * xyz[p, 0] + ny * xyz[p, 1] + nz * xyz[p, 2] + d) <= distance_m
        if count > best_count:
            best_count = count
            best[0] = nx
            best[1] = ny
            best[2] = nz
            best[3] = d
    return best, best_count


@njit(cache=True, error_model="numpy")
def _inlier_moments(
    xyz: np.ndarray, plane: np.ndarray, distance_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Centroid (3,) and scatter matrix (3, 3) of the inliers of ``plane``, summed in a
    fixed order (a threaded BLAS product could differ in the last bits between runs)."""
    total = np.zeros(3)
    count = 0
    for p in range(xyz.shape[0]):
        if (
            abs(plane[0] * xyz[p, 0] + plane[1] * xyz[p, 1] + plane[2] * xyz[p, 2] + plane[3])
            <= distance_m
        ):
            total += xyz[p]
            count += 1
    centroid = total / max(count, 1)
    scatter = np.zeros((3, 3))
    for p in range(xyz.shape[0]):
        if (
            abs(plane[0] * xyz[p, 0] + plane[1] * xyz[p, 1] + plane[2] * xyz[p, 2] + plane[3])
            <= distance_m
        ):
            for a in range(3):
                for b in range(3):
                    scatter[a, b] += (xyz[p, a] - centroid[a]) * (xyz[p, b] - centroid[b])
    return centroid, scatter


def fit_ground_plane(
    points: np.ndarray,
    distance_m: float,
    *,
    seed: int = _FIT_SEED,
    max_points: int = _FIT_MAX_POINTS,
    iterations: int = _FIT_ITERATIONS,
) -> np.ndarray | None:
    """RANSAC road plane ``(a, b, c, d)`` float64, unit normal with ``c > 0``, or None.

    Fitted to the finite returns within 1 m above the cloud's 2nd-percentile height
    (a strided subset of at most ``max_points``), over ``iterations`` random triplets
    drawn with ``seed``, among planes tilted at most :data:`MAX_PLANE_TILT_DEG`; the
    best plane is then refined by least squares on its inliers.  None when fewer than
    3 returns remain, no candidate plane has 3 inliers, or the inliers spread less than
    1 m (standard deviation) in some direction of the plane.  Deterministic.
    """
    xyz = np.asarray(points[:, :3], dtype=np.float64)
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    if xyz.shape[0] < 3:
        return None
    xyz = xyz[xyz[:, 2] <= np.quantile(xyz[:, 2], _FIT_LOW_QUANTILE) + _FIT_BAND_M]
    xyz = np.ascontiguousarray(xyz[:: max(1, math.ceil(xyz.shape[0] / max_points))])
    if xyz.shape[0] < 3:
        return None
    triplets = np.random.default_rng(seed).integers(0, xyz.shape[0], (iterations, 3))
    min_normal_z = math.cos(math.radians(MAX_PLANE_TILT_DEG))
    plane, count = _ransac_plane(xyz, triplets, float(distance_m), min_normal_z)
    if count < 3:
        return None
    centroid, scatter = _inlier_moments(xyz, plane, float(distance_m))
    spread, axes = np.linalg.eigh(scatter / count)
    if spread[1] < _MIN_SPREAD_M**2:
        return None  # the inliers are a strip (a slice of a wall, a kerb), not a road
    normal = axes[:, 0]  # the direction of least spread
    if normal[2] < 0:
        normal = -normal
    if normal[2] < min_normal_z:
        return plane
    return np.r_[normal, -float(normal @ centroid)]


def ground_model(points: np.ndarray, config: LabelConfig) -> GroundModel:
    """The ground rule for one frame under ``config`` (fits a plane for ``"plane"``)."""
    if config.ground == "plane":
        plane = fit_ground_plane(points, config.plane_distance_m)
        if plane is not None:
            return GroundModel(plane, float(config.plane_distance_m), "plane")
        return GroundModel(_HEIGHT_PLANE, float(config.ground_z_m), "height-fallback")
    return GroundModel(_HEIGHT_PLANE, float(config.ground_z_m), "height")
