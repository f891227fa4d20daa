"""Plain-numpy reference of the label kernels (rdbev_data/labels/_kernels.py).

Written from the definitions in the kernels' module docstring, vectorised where numpy
allows and without numba, so the kernels can be compared against it exactly.  The
binning guess comes from ``np.arctan2`` (not the kernels' table) and is then settled by
the same boundary test; the ray traversal is a sorted merge of all x and y boundary
crossings of each ray instead of the kernels' stepping loop.
"""

from __future__ import annotations

import math

import numpy as np

from rdbev_data.config import GridSpec, LabelConfig, RadarConfig
from rdbev_data.labels import BinTable, bin_table, ground_model

MIN_RANGE2_M2 = 1e-6


def ref_ground_mask(points: np.ndarray, plane: np.ndarray, threshold: float) -> np.ndarray:
    x, y, z = (points[:, c].astype(np.float64) for c in range(3))
    with np.errstate(invalid="ignore"):
        return plane[0] * x + plane[1] * y + plane[2] * z + plane[3] < threshold


def ref_bins(x: np.ndarray, y: np.ndarray, table: BinTable) -> np.ndarray:
    """Bin of each return by the boundary test (x, y float64, 2D range >= 1 mm)."""
    n = table.n_bins
    bc, bs = table.boundary_cos, table.boundary_sin
    angle = np.mod(np.arctan2(y, x), 2 * math.pi)
    k = np.clip(np.floor(angle / (2 * math.pi / n)).astype(np.int64), 0, n - 1)
    for _ in range(16):
        down = bc[k] * y - bs[k] * x < 0.0
        up = ~down & (bc[k + 1] * y - bs[k + 1] * x >= 0.0)
        if not (down.any() or up.any()):
            break
        k = np.where(down, (k - 1) % n, np.where(up, (k + 1) % n, k))
    ok = (bc[k] * y - bs[k] * x >= 0.0) & (bc[k + 1] * y - bs[k + 1] * x < 0.0)
    assert ok.all(), "reference binning did not settle"
    return k


def ref_scan(
    points: np.ndarray,
    plane: np.ndarray,
    threshold: float,
    table: BinTable,
    arc: tuple[int, int],
    grid: GridSpec,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    height, width = grid.shape
    n_cells = height * width
    n = table.n_bins
    bc, bs = table.boundary_cos, table.boundary_sin
    x, y, z = (points[:, c].astype(np.float64) for c in range(3))
    with np.errstate(invalid="ignore", over="ignore"):
        r2 = x * x + y * y
        valid = np.isfinite(z) & (r2 >= MIN_RANGE2_M2) & (r2 < np.inf)
    x, y, z, r2 = (np.where(valid, v, 1.0) for v in (x, y, z, r2))
    if arc[0] >= 0:
        f, last = arc
        in_arc = (bc[f] * y - bs[f] * x >= 0.0) & (bc[last + 1] * y - bs[last + 1] * x < 0.0)
    else:
        in_arc = np.ones(x.shape, bool)
    used = valid & in_arc
    fi = np.floor((x - grid.x_min_m) / grid.res_m)
    fj = np.floor((y - grid.y_min_m) / grid.res_m)
    inside = (fi >= 0) & (fi < height) & (fj >= 0) & (fj < width)
    cell = np.where(
        inside,
        np.where(inside, fi, 0).astype(np.int64) * width + np.where(inside, fj, 0).astype(np.int64),
        n_cells,
    )
    ground = plane[0] * x + plane[1] * y + plane[2] * z + plane[3] < threshold
    k = ref_bins(x, y, table)
    occupied = np.zeros(n_cells, np.uint8)
    occupied[cell[used & ~ground & inside]] = 1
    bin_key = np.full(2 * n, np.inf)
    bin_cell = np.full(2 * n, n_cells, np.int64)
    for is_ground, offset in ((False, 0), (True, n)):
        sel = np.nonzero(used & (ground == is_ground))[0]
        key = -r2[sel] if is_ground else r2[sel]
        order = np.lexsort((cell[sel], key, k[sel]))
        kb = k[sel][order]
        first = np.ones(kb.shape, bool)
        first[1:] = kb[1:] != kb[:-1]
        bin_key[offset + kb[first]] = key[order][first]
        bin_cell[offset + kb[first]] = cell[sel][order][first]
    counts = np.array(
        [
            (used & ground).sum(),
            (used & ~ground).sum(),
            (~valid).sum(),
            (valid & ~in_arc).sum(),
        ],
        np.int64,
    )
    return occupied.reshape(height, width), bin_key, bin_cell, counts


def ref_ray_ends(bin_key: np.ndarray, bin_cell: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = bin_key.shape[0] // 2
    near, far = bin_key[:n], bin_key[n:]
    end_r2 = np.where(near < np.inf, near, np.where(far < np.inf, -far, -1.0))
    end_cell = np.where(
        near < np.inf, bin_cell[:n], np.where(far < np.inf, bin_cell[n:], bin_cell[:n])
    )
    return end_r2, end_cell


def _crossings(i0: int, d: float, lo: float, res: float, size: int) -> tuple[np.ndarray, int]:
    """Parameters t of the boundary crossings along one axis until the ray leaves the
    grid (the leaving crossing included), and the step sign."""
    if d > 0:
        bounds = np.arange(i0 + 1, size + 1)
        step = 1
    elif d < 0:
        bounds = np.arange(i0, -1, -1)
        step = -1
    else:
        return np.empty(0), 0
    return (lo + bounds * res) / d, step


def ref_march(
    end_r2: np.ndarray, end_cell: np.ndarray, table: BinTable, grid: GridSpec
) -> np.ndarray:
    height, width = grid.shape
    n_cells = height * width
    res = grid.res_m
    x_min, y_min = grid.x_min_m, grid.y_min_m
    x_max, y_max = x_min + height * res, y_min + width * res
    observed = np.zeros(n_cells, np.uint8)
    for k in np.nonzero(end_r2 >= 0)[0]:
        if end_cell[k] < n_cells:
            observed[end_cell[k]] = 1
        t_end = np.sqrt(end_r2[k])
        dx, dy = table.centre_cos[k], table.centre_sin[k]
        t_in, t_out = 0.0, t_end
        for d, lo, hi in ((dx, x_min, x_max), (dy, y_min, y_max)):
            if d > 0:
                t_in, t_out = max(t_in, lo / d), min(t_out, hi / d)
            elif d < 0:
                t_in, t_out = max(t_in, hi / d), min(t_out, lo / d)
            elif not lo <= 0.0 < hi:
                t_in, t_out = 1.0, 0.0
        if t_in >= t_out:
            continue
        i0 = int(min(max(np.floor((t_in * dx - x_min) / res), 0.0), height - 1.0))
        j0 = int(min(max(np.floor((t_in * dy - y_min) / res), 0.0), width - 1.0))
        tx, sx = _crossings(i0, dx, x_min, res, height)
        ty, sy = _crossings(j0, dy, y_min, res, width)
        t = np.concatenate([tx, ty])
        is_x = np.concatenate([np.ones(tx.size, bool), np.zeros(ty.size, bool)])
        order = np.lexsort((is_x, t))  # by t; on a tie the y crossing first
        t, is_x = t[order], is_x[order]
        i = i0 + sx * np.cumsum(is_x)
        j = j0 + sy * np.cumsum(~is_x)
        stop = (t > t_end) | (i < 0) | (i >= height) | (j < 0) | (j >= width)
        n_ok = int(np.argmax(stop)) if stop.any() else t.size
        observed[i0 * width + j0] = 1
        observed[i[:n_ok] * width + j[:n_ok]] = 1
    return observed.reshape(height, width)


def ref_compose(
    occupied: np.ndarray, observed: np.ndarray, hfov: np.ndarray, occluded_occupied_observed: bool
) -> np.ndarray:
    occ = occupied != 0
    seen = (observed != 0) | (occ if occluded_occupied_observed else False)
    states = np.where(hfov, np.where(seen, np.where(occ, 3, 2), 1), 0)
    return states.astype(np.uint8)


def ref_hfov(grid: GridSpec, radar: RadarConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell by cell with math.atan2: (mask, range_m, azimuth_deg)."""
    height, width = grid.shape
    mask = np.zeros((height, width), bool)
    range_m = np.zeros((height, width))
    azimuth = np.zeros((height, width))
    yaw = math.radians(radar.yaw_deg)
    for i in range(height):
        for j in range(width):
            dx = grid.x_min_m + (i + 0.5) * grid.res_m - radar.x_m
            dy = grid.y_min_m + (j + 0.5) * grid.res_m - radar.y_m
            fwd = math.cos(yaw) * dx + math.sin(yaw) * dy
            left = -math.sin(yaw) * dx + math.cos(yaw) * dy
            az = math.degrees(math.atan2(left, fwd))
            mask[i, j] = fwd > 0 and abs(az) <= radar.hfov_deg / 2
            range_m[i, j] = math.hypot(fwd, left)
            azimuth[i, j] = az
    return mask, range_m, azimuth


def ref_label_frame(
    points: np.ndarray,
    grid: GridSpec,
    hfov: np.ndarray,
    config: LabelConfig,
) -> dict[str, np.ndarray]:
    """Every bin (no arc restriction): states plus the intermediate masks."""
    ground = ground_model(points, config)
    table = bin_table(config.bin_deg)
    occupied, bin_key, bin_cell, counts = ref_scan(
        points, ground.plane, ground.threshold_m, table, (-1, -1), grid
    )
    end_r2, end_cell = ref_ray_ends(bin_key, bin_cell)
    observed = ref_march(end_r2, end_cell, table, grid)
    states = ref_compose(occupied, observed, hfov, config.occluded_occupied_observed)
    return {"states": states, "occupied": occupied, "observed": observed, "counts": counts}
