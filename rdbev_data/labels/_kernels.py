"""Numba kernels of the label stage: azimuth binning, ray marching, state composition.

Definitions (the tests' numpy reference, ``tests/labels/reference.py``, implements the
same definitions independently and must agree exactly):

Azimuth bins.  ``n_bins = 360 / bin_deg`` bins (``bin_deg`` must divide 360) around the
LiDAR origin; boundary ``k`` is the unit vector ``b_k`` at ``k * bin_deg`` degrees
(counter-clockwise from +x), tabulated once in float64 (:func:`bin_table`).  A return
``p = (x, y)`` lies in bin ``k`` when ``cross(b_k, p) >= 0`` and ``cross(b_{k+1}, p) < 0``
with ``cross(b, p) = b_x * y - b_y * x``.  That test is exact arithmetic on tabulated
values, so a point on a boundary falls in the same bin whichever libm computes atan2;
the kernel only uses a polynomial atan to guess the bin and then applies the test.
Returns closer than :data:`MIN_RANGE_M` to the origin in 2D, or with a non-finite
coordinate, have no bin; they are ignored and counted.

Per bin the nearest non-ground return (smallest 2D range) ends the ray; a bin without
non-ground returns ends at its farthest ground return; a bin with no return marks
nothing.  Ties in range go to the smaller flat cell index ``i * W + j`` (returns outside
the grid rank last), so the result does not depend on point order.

Ray marching.  Each bin's ray leaves the LiDAR origin along the bin's *centre* azimuth
``(k + 0.5) * bin_deg`` and is marched through the grid with an exact grid traversal in
the manner of Amanatides and Woo (1987): the parameter ``t`` (metres along the ray) of
the next x and y cell boundary is computed directly from the boundary index,
``t = (x_min + b * res) / d_x``, not accumulated, so no rounding drifts along the ray.
The ray is clipped to the grid box; a ray that only touches the box in a point marks
nothing.  From the cell where the ray enters the grid, the traversal steps across the
nearer boundary (the y boundary first on an exact tie, i.e. through a corner), marking
every cell it enters, and stops at the first boundary beyond the ray's end range
``t_end`` (so the cell holding the ray's end is marked; a boundary exactly at ``t_end``
is crossed) or when it leaves the grid (a ray ending beyond the grid marks its whole
in-grid path).  The cell holding the return that ended the ray is marked as well: the
centre ray passes up to ``r * bin_deg / 2`` beside that return, and the occluder's own
cell is observed by definition.

The centre azimuth, rather than the return's own azimuth, keeps each bin's ray fixed
whichever return ended it (only its length varies), so a return added beyond a ray's
end changes no cell the ray crossed before its end: it either changes nothing (the bin
already ends at a nearer obstacle) or lengthens the same ray.

Cells: row ``i = floor((x - x_min) / res)``, column ``j = floor((y - y_min) / res)`` in
float64 (:class:`~rdbev_data.config.GridSpec`); the grid box is ``H * res`` by
``W * res`` from ``(x_min, y_min)``.

States (uint8): 0 outside the radar HFOV, 1 unknown (in the HFOV, not observed),
2 free (observed, no non-ground return), 3 occupied (observed, at least one non-ground
return).  ``occluded_occupied_observed`` (:class:`~rdbev_data.config.LabelConfig`):
False (default, the paper's reading): observed means marked by a ray as above, so a
cell holding returns behind the nearest obstacle of every bin that covers it is
unknown (1), even though it holds returns.  True: every cell holding a non-ground
return also counts as observed, so it is occupied (3) wherever it lies in the HFOV;
ground returns behind an occluder still observe nothing.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numba import njit

from ..errors import ConfigError

MIN_RANGE_M = 1e-3
_MIN_RANGE2_M2 = 1e-6
_PI = math.pi
_HALF_PI = math.pi / 2
_TWO_PI = 2 * math.pi

STATE_OUTSIDE = 0
STATE_UNKNOWN = 1
STATE_FREE = 2
STATE_OCCUPIED = 3


class BinTable(NamedTuple):
    """Azimuth bins: ``boundary_cos/sin`` float64 (n_bins + 1,) with the last equal to the
    first (360 deg = 0 deg); ``centre_cos/sin`` float64 (n_bins,) of the bin centres."""

    bin_deg: float
    n_bins: int
    boundary_cos: np.ndarray
    boundary_sin: np.ndarray
    centre_cos: np.ndarray
    centre_sin: np.ndarray


@lru_cache(maxsize=8)
def bin_table(bin_deg: float) -> BinTable:
    """The azimuth bin table for ``bin_deg`` (which must divide 360 degrees)."""
    n_float = 360.0 / bin_deg if bin_deg > 0 else math.inf
    n_bins = round(n_float) if math.isfinite(n_float) else 0
    if n_bins < 1 or abs(n_bins * bin_deg - 360.0) > 1e-6:
        raise ConfigError(
            f"labels.bin_deg = {bin_deg!r} must divide 360 degrees into whole bins "
            "(e.g. 0.05, 0.1, 0.2)"
        )
    angles = np.deg2rad(np.arange(n_bins + 1, dtype=np.float64) * (360.0 / n_bins))
    bcos, bsin = np.cos(angles), np.sin(angles)
    # Exact zeros on the axes make quadrant boundaries exact (cos 90 deg is 6e-17).
    bcos[np.abs(bcos) < 1e-12] = 0.0
    bsin[np.abs(bsin) < 1e-12] = 0.0
    bcos[-1], bsin[-1] = bcos[0], bsin[0]
    centres = np.deg2rad((np.arange(n_bins, dtype=np.float64) + 0.5) * (360.0 / n_bins))
    tables = [bcos, bsin, np.cos(centres), np.sin(centres)]
    for array in tables:
        array.setflags(write=False)
    return BinTable(360.0 / n_bins, n_bins, *tables)


@njit(cache=True, error_model="numpy", inline="always")
def _atan01(t: float) -> float:
    # Abramowitz & Stegun 4.4.49, |error| <= 2e-8 rad on [0, 1]: only the bin guess.
    t2 = t * t
    p = -0.0161657367 + t2 * 0.0028662257
    p = 0.0429096138 + t2 * p
    p = -0.0752896400 + t2 * p
    p = 0.1065626393 + t2 * p
    p = -0.1420889944 + t2 * p
    p = 0.1999355085 + t2 * p
    p = -0.3333314528 + t2 * p
    return t * (1.0 + t2 * p)


# Returns are processed in chunks: copied into float64 columns (keeping only those that
# count), then a branch-free loop that the compiler vectorises computes cell, key and a
# bin guess for the whole chunk, then a scalar loop settles the bins and reduces.  Split
# like this the work is about twice as fast as one loop doing everything per return.
_CHUNK = 1024


@njit(cache=True, error_model="numpy")
def scan_points(
    points: np.ndarray,
    plane: np.ndarray,
    ground_threshold: float,
    bcos: np.ndarray,
    bsin: np.ndarray,
    arc_first: int,
    arc_last: int,
    x_min: float,
    y_min: float,
    res: float,
    height: int,
    width: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One pass over the returns: occupancy and per-bin reductions.

    ``points`` float (N, >=3) x, y, z in the LiDAR frame; a return is ground when
    ``plane[0] x + plane[1] y + plane[2] z + plane[3] < ground_threshold`` (the height
    rule is ``plane = (0, 0, 1, 0)`` with threshold ``ground_z_m``).  Only returns in bins
    ``arc_first..arc_last`` (inclusive, an arc of less than 180 deg) are used; ``arc_first
    = -1`` uses all bins.  The arc test is the bin boundary test on the arc's two outer
    boundaries, so a return is used exactly when its bin is in the arc.

    Returns ``occupied`` uint8 (H, W) (1 where a non-ground return lies), ``bin_key``
    float64 (2 n_bins,) and ``bin_cell`` int64 (2 n_bins,): slot ``k`` holds the nearest
    non-ground return of bin ``k`` (key = squared 2D range), slot ``n_bins + k`` the
    farthest ground return (key = minus squared range); key inf = no such return; the
    cell is flat ``i * W + j``, ``H * W`` outside the grid.  ``counts`` int64 (4,):
    ground, non-ground, ignored (non-finite or at the origin), outside the arc.
    """
    n_bins = bcos.shape[0] - 1
    n_cells = height * width
    occupied = np.zeros(n_cells + 1, np.uint8)
    bin_key = np.full(2 * n_bins, np.inf)
    bin_cell = np.full(2 * n_bins, n_cells, np.int64)
    all_bins = arc_first < 0
    lo_cos = bcos[max(arc_first, 0)]
    lo_sin = bsin[max(arc_first, 0)]
    hi_cos = bcos[max(arc_last, 0) + 1]
    hi_sin = bsin[max(arc_last, 0) + 1]
    pa = plane[0]
    pb = plane[1]
    pc = plane[2]
    pd = plane[3]
    bin_scale = n_bins / _TWO_PI
    xs = np.empty(_CHUNK)
    ys = np.empty(_CHUNK)
    zs = np.empty(_CHUNK)
    guess = np.empty(_CHUNK, np.int64)
    cells = np.empty(_CHUNK, np.int64)
    keys = np.empty(_CHUNK)
    n_points = points.shape[0]
    n_ground = 0
    n_ignored = 0
    n_outside = 0
    for start in range(0, n_points, _CHUNK):
        stop = min(start + _CHUNK, n_points)
        m = 0
        for p in range(start, stop):
            x = np.float64(points[p, 0])
            y = np.float64(points[p, 1])
            z = np.float64(points[p, 2])
            r2 = x * x + y * y
            # Branches, not flags: a scan comes in azimuth order, so they predict well.
            if not (np.isfinite(z) and r2 >= _MIN_RANGE2_M2 and r2 < np.inf):
                n_ignored += 1
                continue
            if not (all_bins or (lo_cos * y - lo_sin * x >= 0.0 and hi_cos * y - hi_sin * x < 0.0)):
                n_outside += 1
                continue
            xs[m] = x
            ys[m] = y
            zs[m] = z
            m += 1
        for q in range(m):
            x = xs[q]
            y = ys[q]
            z = zs[q]
            fi = np.floor((x - x_min) / res)
            fj = np.floor((y - y_min) / res)
            inside = (fi >= 0.0) & (fi < height) & (fj >= 0.0) & (fj < width)
            cells[q] = int(fi) * width + int(fj) if inside else n_cells
            ax = abs(x)
            ay = abs(y)
            swap = ay > ax
            angle = _atan01((ax if swap else ay) / (ay if swap else ax))
            angle = _HALF_PI - angle if swap else angle
            angle = _PI - angle if x < 0.0 else angle
            angle = _TWO_PI - angle if y < 0.0 else angle
            k = int(angle * bin_scale)
            ground = pa * x + pb * y + pc * z + pd < ground_threshold
            guess[q] = min(k, n_bins - 1) + (n_bins if ground else 0)
            keys[q] = -(x * x + y * y) if ground else x * x + y * y
        for q in range(m):
            x = xs[q]
            y = ys[q]
            ground = guess[q] >= n_bins
            k = guess[q] - n_bins if ground else guess[q]
            # Walk from the guess (within a bin) to the unique bin that passes the
            # boundary test; the test has exactly one solution off the origin.
            while True:
                if bcos[k] * y - bsin[k] * x < 0.0:
                    k = k - 1 if k > 0 else n_bins - 1
                elif bcos[k + 1] * y - bsin[k + 1] * x >= 0.0:
                    k = k + 1 if k < n_bins - 1 else 0
                else:
                    break
            n_ground += ground
            cell = cells[q]
            # Branch-free on purpose: ground and nearer/farther are unpredictable.
            occupied[cell] |= not ground
            slot = k + n_bins if ground else k
            key = keys[q]
            old_key = bin_key[slot]
            old_cell = bin_cell[slot]
            better = (key < old_key) | ((key == old_key) & (cell < old_cell))
            bin_key[slot] = key if better else old_key
            bin_cell[slot] = cell if better else old_cell
    counts = np.zeros(4, np.int64)
    counts[0] = n_ground
    counts[1] = n_points - n_ignored - n_outside - n_ground
    counts[2] = n_ignored
    counts[3] = n_outside
    return occupied[:n_cells].reshape((height, width)), bin_key, bin_cell, counts


@njit(cache=True, error_model="numpy")
def ray_ends(bin_key: np.ndarray, bin_cell: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each bin's ray end: squared 2D range (-1: no return, no ray) and the end return's
    cell, from :func:`scan_points`' ``bin_key``/``bin_cell``."""
    n_bins = bin_key.shape[0] // 2
    end_r2 = np.empty(n_bins)
    end_cell = np.empty(n_bins, np.int64)
    for k in range(n_bins):
        if bin_key[k] < np.inf:
            end_r2[k] = bin_key[k]
            end_cell[k] = bin_cell[k]
        elif bin_key[n_bins + k] < np.inf:
            end_r2[k] = -bin_key[n_bins + k]
            end_cell[k] = bin_cell[n_bins + k]
        else:
            end_r2[k] = -1.0
            end_cell[k] = bin_cell[k]
    return end_r2, end_cell


@njit(cache=True, error_model="numpy", inline="always")
def _clip_axis(d: float, lo: float, hi: float, t_in: float, t_out: float) -> tuple[float, float]:
    """The ray's span ``t_in..t_out`` clipped to ``lo <= x < hi`` along one axis (direction
    component ``d``); an empty span (``t_in >= t_out``) when the ray runs beside the box."""
    if d > 0.0:
        return max(t_in, lo / d), min(t_out, hi / d)
    if d < 0.0:
        return max(t_in, hi / d), min(t_out, lo / d)
    if lo <= 0.0 < hi:
        return t_in, t_out
    return t_in, -np.inf


@njit(cache=True, error_model="numpy", inline="always")
def _first_boundary(d: float, cell: int, lo: float, res: float) -> tuple[int, int, float]:
    """Along one axis from ``cell``: the step (+1, -1, 0), the index of the first cell
    boundary crossed and its ``t`` (inf when the ray runs parallel to the axis)."""
    if d > 0.0:
        return 1, cell + 1, (lo + (cell + 1) * res) / d
    if d < 0.0:
        return -1, cell, (lo + cell * res) / d
    return 0, 0, np.inf


@njit(cache=True, error_model="numpy", inline="always")
def _cross(
    cell: int, step: int, bound: int, d: float, lo: float, res: float
) -> tuple[int, int, float]:
    """Across the next boundary along one axis: the cell entered, the index of the
    boundary after it and that boundary's ``t``."""
    bound += step
    return cell + step, bound, (lo + bound * res) / d


@njit(cache=True, error_model="numpy")
def march_rays(
    end_r2: np.ndarray,
    end_cell: np.ndarray,
    ccos: np.ndarray,
    csin: np.ndarray,
    x_min: float,
    y_min: float,
    res: float,
    height: int,
    width: int,
) -> np.ndarray:
    """Observed cells, uint8 (H, W): every ray's traversal up to its end, plus end cells."""
    n_cells = height * width
    observed = np.zeros(n_cells, np.uint8)
    x_max = x_min + height * res
    y_max = y_min + width * res
    for k in range(end_r2.shape[0]):
        r2 = end_r2[k]
        if r2 < 0.0:
            continue
        if end_cell[k] < n_cells:
            observed[end_cell[k]] = 1
        t_end = math.sqrt(r2)
        dx = ccos[k]
        dy = csin[k]
        t_in, t_out = _clip_axis(dx, x_min, x_max, 0.0, t_end)
        t_in, t_out = _clip_axis(dy, y_min, y_max, t_in, t_out)
        if t_in >= t_out:
            continue
        i = int(min(max(np.floor((t_in * dx - x_min) / res), 0.0), height - 1.0))
        j = int(min(max(np.floor((t_in * dy - y_min) / res), 0.0), width - 1.0))
        step_i, bound_i, t_next_i = _first_boundary(dx, i, x_min, res)
        step_j, bound_j, t_next_j = _first_boundary(dy, j, y_min, res)
        while True:
            observed[i * width + j] = 1
            if t_next_i < t_next_j:
                if t_next_i > t_end:
                    break
                i, bound_i, t_next_i = _cross(i, step_i, bound_i, dx, x_min, res)
                if i < 0 or i >= height:
                    break
            else:
                if t_next_j > t_end:
                    break
                j, bound_j, t_next_j = _cross(j, step_j, bound_j, dy, y_min, res)
                if j < 0 or j >= width:
                    break
    return observed.reshape((height, width))


@njit(cache=True, error_model="numpy")
def compose_states(
    occupied: np.ndarray,
    observed: np.ndarray,
    hfov: np.ndarray,
    occluded_occupied_observed: bool,
) -> np.ndarray:
    """State grid uint8 (H, W) from occupancy, observability and HFOV masks (all (H, W))."""
    height, width = occupied.shape
    states = np.empty((height, width), np.uint8)
    for i in range(height):
        for j in range(width):
            occ = occupied[i, j] != 0
            if not hfov[i, j]:
                states[i, j] = STATE_OUTSIDE
            elif observed[i, j] != 0 or (occluded_occupied_observed and occ):
                states[i, j] = STATE_OCCUPIED if occ else STATE_FREE
            else:
                states[i, j] = STATE_UNKNOWN
    return states
