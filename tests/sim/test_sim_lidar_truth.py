"""The simulated LiDAR and the occupancy truth."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from rdbev_data.config import GridSpec, LidarConfig
from rdbev_data.errors import SimError
from rdbev_data.sim import (
    LidarModel,
    LidarSimOptions,
    Motion,
    SurfaceClass,
    TruthWriter,
    build_scene,
    load_truth,
    pole,
    vehicle,
    wall,
)
from rdbev_data.sim._truth import rasterize_polygon, truth_frame

CFG = LidarConfig()


def test_default_scanner_is_the_real_one() -> None:
    model = LidarModel(CFG)
    assert model.n_rays == 128 * 1800 == 230_400
    el = np.degrees(np.arcsin(model.directions[:, 2]))
    assert el.min() == pytest.approx(-25.0) and el.max() == pytest.approx(15.0)
    assert model.ring.min() == 0 and model.ring.max() == 127
    assert model.fire_time_s.min() == 0.0 and model.fire_time_s.max() < 0.1
    light = LidarModel(CFG, LidarSimOptions(azimuth_decimation=4))
    assert light.n_rays == 128 * 450
    with pytest.raises(SimError, match="azimuth_decimation"):
        LidarSimOptions(azimuth_decimation=0)
    with pytest.raises(SimError, match="noise"):
        LidarSimOptions(range_noise_m=-1.0)


@pytest.fixture(scope="module")
def wall_scene():
    rng = np.random.default_rng(0)
    # a wall 20 m ahead facing the ego, and a car beside the road
    return build_scene(
        rng,
        [
            (wall(10.0, 3.0), Motion(20.0, 0.0, 0.0, math.pi / 2), 0.0),
            (vehicle(rng, 4.5, 1.8, 1.5), Motion(10.0, -4.0, 0.0), 0.0),
        ],
    )


def test_scan_geometry_noise_and_fields(wall_scene) -> None:
    model = LidarModel(CFG, LidarSimOptions(azimuth_decimation=2))
    snap = wall_scene.snapshot(0.0)
    scan = model.scan(wall_scene, snap, np.random.default_rng(1), 3, 100, 105)
    assert scan.index == 3 and scan.stamp_ns == 100 and scan.time_ns == 105
    pts = scan.points()
    assert pts.dtype == np.float32 and pts.shape == (len(scan), 4)
    ground = pts[np.abs(pts[:, 1]) > 12]
    assert np.abs(ground[:, 2] + 1.9).max() < 0.1  # flat ground under a 1.9 m LiDAR
    on_wall = (
        (pts[:, 0] > 19.0) & (pts[:, 0] < 21.0) & (np.abs(pts[:, 1]) < 4.5) & (pts[:, 2] > -1.0)
    )
    assert on_wall.sum() > 100
    # wall face 20 - 0.125 m ahead (thickness 0.25), noise 1.5 cm
    assert np.median(pts[on_wall, 0]) == pytest.approx(19.875, abs=0.02)
    assert 0.005 < pts[on_wall, 0].std() < 0.05
    assert scan.ring.dtype == np.uint16 and scan.time_s.dtype == np.float32
    assert np.all((scan.intensity >= 0) & (scan.intensity <= 255))
    # head-on faces return brighter than the grazing ground of similar reflectivity
    assert np.median(scan.intensity[on_wall]) > np.median(ground[:, 3])


def test_scan_is_deterministic(wall_scene) -> None:
    model = LidarModel(CFG, LidarSimOptions(azimuth_decimation=8))
    snap = wall_scene.snapshot(0.0)
    a = model.scan(wall_scene, snap, np.random.default_rng(5), 0, 0, 0).points()
    b = model.scan(wall_scene, snap, np.random.default_rng(5), 0, 0, 0).points()
    assert np.array_equal(a, b)


def _dense_cells(poly: np.ndarray, grid: GridSpec, n: int = 40) -> set[tuple[int, int]]:
    """Cells with a sub-sample inside the convex polygon (counter-clockwise)."""
    out = set()
    edges = np.roll(poly, -1, 0) - poly
    for i in range(grid.height):
        for j in range(grid.width):
            u = (np.arange(n) + 0.5) / n
            x = grid.x_min_m + (i + u[:, None]) * grid.res_m + 0 * u[None, :]
            y = grid.y_min_m + (j + u[None, :]) * grid.res_m + 0 * u[:, None]
            inside = np.ones_like(x, bool)
            for (ex, ey), (px, py) in zip(edges, poly, strict=True):
                inside &= ex * (y - py) - ey * (x - px) > 0
            if inside.any():
                out.add((i, j))
    return out


def test_rasterize_axis_aligned_square_exactly() -> None:
    grid = GridSpec(res_m=0.5, x_min_m=0.0, x_max_m=5.0, y_min_m=-2.0, y_max_m=2.0)
    square = np.array([[1.0, -0.5], [2.0, -0.5], [2.0, 0.5], [1.0, 0.5]])
    rows, cols = rasterize_polygon(square, grid)
    assert sorted(zip(rows.tolist(), cols.tolist(), strict=True)) == [
        (i, j) for i in (2, 3) for j in (3, 4)
    ]  # cells touching only the boundary are out
    thin = np.array([[3.1, 0.05], [3.2, 0.05], [3.2, 0.15], [3.1, 0.15]])  # a 10 cm pole
    rows, cols = rasterize_polygon(thin, grid)
    assert list(zip(rows.tolist(), cols.tolist(), strict=True)) == [(6, 4)]
    outside = square + np.array([10.0, 0.0])
    assert len(rasterize_polygon(outside, grid)[0]) == 0


@settings(max_examples=20, deadline=None)
@given(
    cx=st.floats(0.5, 4.5),
    cy=st.floats(-1.5, 1.5),
    half=st.floats(0.05, 1.2),
    yaw=st.floats(0, math.pi),
)
@example(cx=1.0, cy=0.0, half=1.0078125, yaw=0.0)  # edges just past cell boundaries
def test_rasterize_matches_dense_sampling(cx: float, cy: float, half: float, yaw: float) -> None:
    grid = GridSpec(res_m=0.5, x_min_m=0.0, x_max_m=5.0, y_min_m=-2.0, y_max_m=2.0)
    c, s = math.cos(yaw), math.sin(yaw)

    def box(hx: float, hy: float) -> np.ndarray:
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        return local @ np.array([[c, s], [-s, c]]) + np.array([cx, cy])

    poly = box(half, half / 2)
    rows, cols = rasterize_polygon(poly, grid)
    exact = set(zip(rows.tolist(), cols.tolist(), strict=True))
    n = 40
    dense = _dense_cells(poly, grid, n)
    assert dense <= exact  # exact overlap finds every cell sampling finds
    # and adds only slivers the sampling cannot see: a strip 2 sample spacings wide
    # always holds a sample, so the box grown by that much finds every extra cell (an
    # edge just past a cell boundary adds a whole row of such slivers)
    grow = 2.0 * grid.res_m / n
    assert exact - dense <= _dense_cells(box(half + grow, half / 2 + grow), grid, n)


def test_truth_frame_and_file(tmp_path) -> None:
    rng = np.random.default_rng(0)
    scene = build_scene(
        rng,
        [
            (vehicle(rng, 4.0, 2.0, 1.5), Motion(20.0, 0.0, 0.0), 0.0),
            (pole(rng, 5.0, 0.1), Motion(10.0, -5.0, 0.0), 0.0),
            (vehicle(rng, 4.0, 2.0, 1.5), Motion(300.0, 0.0, 0.0), 0.0),
        ],
    )
    grid = GridSpec()
    snap = scene.snapshot(0.0)
    truth = truth_frame(scene, snap, grid)
    assert truth.occupancy.shape == grid.shape
    car = truth.occupancy == SurfaceClass.VEHICLE
    rows, cols = np.nonzero(car)
    # 4 m x 2 m car centred 20 m ahead: x 18..22 m, y -1..1 m (the wheels stick out 0)
    assert rows.min() == 36 and rows.max() == 43 and cols.min() == 74 and cols.max() == 77
    assert (truth.occupancy == SurfaceClass.POLE).sum() >= 1
    assert list(truth.object_id) == [0, 1]  # the far car is off the grid
    assert truth.object_pose[0, 0] == pytest.approx(20.0) and truth.object_size[
        0, 0
    ] == pytest.approx(4.0)

    writer = TruthWriter(grid)
    writer.add(truth, 123, 120)
    writer.add(truth_frame(scene, scene.snapshot(0.1), grid), 223, 220)
    a = writer.write(tmp_path / "a" / "seq.npz")
    b = writer.write(tmp_path / "b" / "seq.npz")
    assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()
    data = load_truth(a)
    assert data["occupancy"].shape == (2, *grid.shape) and data["occupancy"].dtype == np.uint8
    assert data["lidar_time_ns"].tolist() == [123, 223]
    assert data["object_offsets"].tolist() == [0, 2, 4]
    assert data["grid"].tolist() == [0.5, 0.0, 60.0, -38.0, 38.0]
    assert data["class_names"][SurfaceClass.VEHICLE] == "vehicle"
    assert data["lidar_pose_world"].shape == (2, 4, 4)


def test_beams_are_dense_around_the_horizon() -> None:
    from rdbev_data.sim._lidar import beam_elevations_deg

    el = beam_elevations_deg(CFG, LidarSimOptions())
    assert len(el) == 128 and np.all(np.diff(el) > 0)
    assert el[0] == -25.0 and el[-1] == 15.0
    band = (el >= -6.0) & (el < 2.0)
    assert band.sum() == 64 and np.diff(el[band]).max() < 0.13
    # rings reach the ground at every few metres out to the 60 m grid edge
    ground_m = 1.9 / np.tan(np.radians(-el[el < 0]))
    far = np.sort(ground_m[(ground_m > 30) & (ground_m < 70)])
    assert far.max() > 60 and np.diff(far).max() < 6
    even = beam_elevations_deg(CFG, LidarSimOptions(dense_fraction=0.0))
    assert np.allclose(np.diff(even), 40 / 127)
    with pytest.raises(SimError, match="dense_band_deg"):
        LidarSimOptions(dense_band_deg=(2.0, -6.0))
