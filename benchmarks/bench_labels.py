"""Label generation speed per LiDAR frame, as ratios to baselines measured in the same run.

One real VLS-128 scan (from ``$RDBEV_TEST_DATA``, see the README's Development section;
about 209,000 points), grid 0.35 m (172 x 218),
default label config (height ground, 0.05 deg bins), reference rig (64 deg HFOV):

1. memory floor: ``points.sum()``, reading the scan's bytes once;
2. ``FrameLabeler.label`` (what ``rdbev labels`` runs): ground removal, binning,
   marching, rasterising, HFOV; only the bins whose wedge can reach the HFOV are used
   (the states are identical to using all bins, which the tests check);
3. the same over all 7200 bins (``hfov_only=False``: the whole LiDAR observability);
4. the plain-numpy reference of the tests (tests/labels/reference.py), all bins;
5. a breakdown of (2) by kernel.

Everything runs on one core (numba kernels are serial; BLAS threads are pinned to 1).
Times are CPU time of the thread, best of several repeats (the machine is shared).  Run:
``python benchmarks/bench_labels.py`` (about 15 s).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sqlite3  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import timeit  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from rdbev_data.config import GridSpec, LabelConfig, RadarConfig  # noqa: E402
from rdbev_data.labels import (  # noqa: E402
    FrameLabeler,
    compose_states,
    ground_model,
    march_rays,
    ray_ends,
    scan_points,
)
from rdbev_data.lidar import decode_velodyne_scan  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "labels"))
sys.path.insert(0, str(REPO / "tests"))
from reference import ref_label_frame  # noqa: E402
from support.real_data import VLS128_BAG, missing_reason, real_data_dir  # noqa: E402

BAG = real_data_dir() / VLS128_BAG


def best_s(fn, number: int, repeat: int = 7) -> float:
    """Best over ``repeat`` runs of the thread's CPU time per call: on the shared machine
    wall time also counts the time other processes hold the core."""
    return min(timeit.repeat(fn, number=number, repeat=repeat, timer=time.thread_time)) / number


def real_scan() -> np.ndarray:
    if not BAG.is_file():
        raise SystemExit(missing_reason(BAG))
    with sqlite3.connect(f"file:{BAG}?mode=ro", uri=True) as con:
        rows = con.execute("SELECT timestamp, data FROM messages ORDER BY timestamp").fetchall()
    t, data = rows[1]  # the first scan is partial; the second is a full revolution
    return decode_velodyne_scan(bytes(data), int(t)).points


def main() -> None:
    points = real_scan()
    grid = GridSpec(0.35)
    radar, config = RadarConfig(), LabelConfig()
    restricted = FrameLabeler(grid, radar, config)
    everything = FrameLabeler(grid, radar, config, hfov_only=False)
    want = restricted.label(points)
    assert np.array_equal(want, everything.label(points))
    ref = ref_label_frame(points, grid, restricted.hfov, config)
    assert np.array_equal(want, ref["states"]), "kernels and reference disagree"

    floor_s = best_s(lambda: points.sum(), 50)
    label_s = best_s(lambda: restricted.label(points), 50)
    full_s = best_s(lambda: everything.label(points), 20)
    ref_s = best_s(lambda: ref_label_frame(points, grid, restricted.hfov, config), 1, repeat=3)

    table = restricted.table
    ground = ground_model(points, config)
    h, w = grid.shape
    first, last = restricted.arc

    def scan() -> tuple:
        return scan_points(
            points, ground.plane, ground.threshold_m, table.boundary_cos, table.boundary_sin,
            first, last, grid.x_min_m, grid.y_min_m, grid.res_m, h, w,
        )  # fmt: skip

    occupied, bin_key, bin_cell, counts = scan()
    end_r2, end_cell = ray_ends(bin_key, bin_cell)

    def march() -> np.ndarray:
        return march_rays(
            end_r2, end_cell, table.centre_cos, table.centre_sin,
            grid.x_min_m, grid.y_min_m, grid.res_m, h, w,
        )  # fmt: skip

    observed = march()
    scan_s = best_s(scan, 50)
    march_s = best_s(march, 50)
    compose_s = best_s(lambda: compose_states(occupied, observed, restricted.hfov, False), 200)

    n = points.shape[0]
    rays = int((end_r2 >= 0).sum())
    print(f"one VLS-128 scan: {n} points ({points.nbytes / 1e6:.1f} MB), grid 0.35 m {h} x {w}")
    print(f"bins used: {first}..{last} ({rays} rays; {int(counts[3])} returns outside them)")
    print(f"  memory floor points.sum()   {floor_s * 1e3:8.3f} ms")
    print(f"  FrameLabeler.label          {label_s * 1e3:8.3f} ms   {1 / label_s:7.0f} frames/s")
    print(f"    scan_points               {scan_s * 1e3:8.3f} ms")
    print(f"    march_rays                {march_s * 1e3:8.3f} ms")
    print(f"    compose_states            {compose_s * 1e3:8.3f} ms")
    print(f"  all 7200 bins               {full_s * 1e3:8.3f} ms   {1 / full_s:7.0f} frames/s")
    print(f"  numpy reference (all bins)  {ref_s * 1e3:8.3f} ms   {1 / ref_s:7.1f} frames/s")
    print("ratios")
    print(f"  reference / FrameLabeler    {ref_s / label_s:8.1f} x")
    print(f"  reference / all bins        {ref_s / full_s:8.1f} x")
    print(f"  FrameLabeler / floor        {label_s / floor_s:8.1f} x")
    print(f"  all bins / floor            {full_s / floor_s:8.1f} x")


if __name__ == "__main__":
    main()
