"""Label kernels against the numpy reference (exactly) and hand-computed examples."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support.labels import kernel_label, kernel_scan, random_cloud

from rdbev_data.config import GridSpec, LabelConfig
from rdbev_data.errors import ConfigError
from rdbev_data.labels import (
    bin_table,
    compose_states,
    ground_mask,
    march_rays,
    ray_ends,
)

from .reference import (
    ref_bins,
    ref_compose,
    ref_ground_mask,
    ref_label_frame,
    ref_march,
    ref_ray_ends,
    ref_scan,
)

GRIDS = [
    GridSpec(0.5),
    GridSpec(0.35),
    # the origin inside the grid, odd extents: rays leave through every side
    GridSpec(res_m=0.4, x_min_m=-20.0, x_max_m=21.1, y_min_m=-10.3, y_max_m=30.0),
    # the origin outside the grid: rays enter it through a side
    GridSpec(res_m=0.7, x_min_m=5.0, x_max_m=40.0, y_min_m=3.0, y_max_m=33.0),
]
BIN_DEGS = [0.05, 0.2, 1.0, 7.2]  # 7.2: a bin centre exactly at 90 deg


def _assert_same(kernel: dict[str, np.ndarray], ref: dict[str, np.ndarray]) -> None:
    for name in ("occupied", "observed", "states", "counts"):
        np.testing.assert_array_equal(kernel[name], ref[name], err_msg=name)


@pytest.mark.parametrize("grid", GRIDS, ids=lambda g: f"{g.res_m}@{g.x_min_m},{g.y_min_m}")
@pytest.mark.parametrize("bin_deg", BIN_DEGS)
def test_label_kernels_match_reference_on_random_clouds(grid: GridSpec, bin_deg: float) -> None:
    rng = np.random.default_rng(int(bin_deg * 1000) + int(grid.res_m * 100))
    config = LabelConfig(bin_deg=bin_deg)
    hfov = rng.random(grid.shape) < 0.7
    for n in (1, 40, 3000):
        points = random_cloud(rng, n)
        _assert_same(
            kernel_label(points, grid, hfov, config), ref_label_frame(points, grid, hfov, config)
        )


@pytest.mark.parametrize("occluded", [False, True])
def test_scan_reductions_match_reference(occluded: bool) -> None:
    rng = np.random.default_rng(3)
    grid = GridSpec(0.35)
    config = LabelConfig(occluded_occupied_observed=occluded)
    table = bin_table(config.bin_deg)
    points = random_cloud(rng, 20_000)
    # duplicates: ties in range are broken by the cell, whatever the order
    points = np.concatenate([points, points[::7]])
    got = kernel_scan(points, grid, config)
    want = ref_scan(
        points, np.array([0.0, 0.0, 1.0, 0.0]), config.ground_z_m, table, (-1, -1), grid
    )
    for g, w, name in zip(got, want, ("occupied", "bin_key", "bin_cell", "counts"), strict=True):
        np.testing.assert_array_equal(g, w, err_msg=name)
    ends = ray_ends(got[1], got[2])
    for g, w in zip(ends, ref_ray_ends(want[1], want[2]), strict=True):
        np.testing.assert_array_equal(g, w)
    hfov = np.ones(grid.shape, bool)
    h, w = grid.shape
    observed = march_rays(
        *ends, table.centre_cos, table.centre_sin, grid.x_min_m, grid.y_min_m, grid.res_m, h, w
    )
    np.testing.assert_array_equal(observed, ref_march(*ends, table, grid))
    np.testing.assert_array_equal(
        compose_states(got[0], observed, hfov, occluded),
        ref_compose(got[0], observed, hfov, occluded),
    )


def test_scan_with_an_arc_uses_exactly_the_bins_of_the_arc() -> None:
    rng = np.random.default_rng(5)
    grid = GridSpec(0.5)
    config = LabelConfig()
    table = bin_table(config.bin_deg)
    points = random_cloud(rng, 20_000)
    full = kernel_scan(points, grid, config)
    for arc in ((6565, 634), (100, 900), (3000, 3001), (7000, 7199)):
        part = kernel_scan(points, grid, config, arc)
        want = ref_scan(points, np.array([0.0, 0.0, 1.0, 0.0]), config.ground_z_m, table, arc, grid)
        for g, w in zip(part, want, strict=True):
            np.testing.assert_array_equal(g, w)
        first, last = arc
        bins = (
            np.arange(first, last + 1)
            if first <= last
            else np.r_[first : table.n_bins, 0 : last + 1]
        )
        n = table.n_bins
        slots = np.r_[bins, bins + n]
        np.testing.assert_array_equal(part[1][slots], full[1][slots])
        np.testing.assert_array_equal(part[2][slots], full[2][slots])
        others = np.setdiff1d(np.arange(2 * n), slots)
        assert np.all(part[1][others] == np.inf)
        assert part[3][3] > 0 and part[3][:3].sum() + part[3][3] == points.shape[0]


def test_binning_matches_the_boundary_definition() -> None:
    table = bin_table(0.05)
    rng = np.random.default_rng(11)
    angles = np.r_[rng.uniform(0, 2 * math.pi, 5000), np.deg2rad(np.arange(0, 360, 0.05))]
    radii = rng.uniform(0.5, 200, angles.size)
    x, y = radii * np.cos(angles), radii * np.sin(angles)
    k = ref_bins(x, y, table)
    deg = np.degrees(np.mod(np.arctan2(y, x), 2 * math.pi))
    # away from boundaries the bin is floor(azimuth / 0.05)
    clear = np.abs(deg / 0.05 - np.round(deg / 0.05)) > 1e-6
    np.testing.assert_array_equal(k[clear], np.floor(deg[clear] / 0.05).astype(int) % 7200)
    # points exactly on the axes go to the bin that starts there
    axes = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    assert ref_bins(axes[:, 0], axes[:, 1], table).tolist() == [0, 1800, 3600, 5400]
    points = np.zeros((4, 4), np.float32)
    points[:, :2] = axes * 10
    points[:, 2] = 1.0
    _, bin_key, _, _ = kernel_scan(points, GridSpec(0.5), LabelConfig())
    assert np.nonzero(bin_key[:7200] < np.inf)[0].tolist() == [0, 1800, 3600, 5400]


def test_bin_table() -> None:
    table = bin_table(0.05)
    assert table.n_bins == 7200
    assert table.boundary_cos.shape == (7201,) and table.centre_cos.shape == (7200,)
    assert table.boundary_cos[1800] == 0.0 and table.boundary_sin[3600] == 0.0
    assert (table.boundary_cos[-1], table.boundary_sin[-1]) == (1.0, 0.0)
    assert not table.boundary_cos.flags.writeable
    np.testing.assert_allclose(
        np.degrees(np.arctan2(table.centre_sin, table.centre_cos))[:3], [0.025, 0.075, 0.125]
    )


@pytest.mark.parametrize("bad", [0.07, 0.0, -1.0, 7.0])
def test_bin_table_rejects_bins_that_do_not_divide_360(bad: float) -> None:
    with pytest.raises(ConfigError, match=r"labels.bin_deg = .* must divide 360 degrees"):
        bin_table(bad)


def test_ground_mask_matches_reference() -> None:
    rng = np.random.default_rng(2)
    points = random_cloud(rng, 5000)
    for plane, threshold in (((0.0, 0.0, 1.0, 0.0), -1.6), ((0.05, -0.02, 0.998, 1.9), 0.2)):
        p = np.array(plane)
        np.testing.assert_array_equal(
            ground_mask(points, p, threshold), ref_ground_mask(points, p, threshold)
        )


# Hand-computed examples on the 0.5 m grid (120 x 152, the origin at row 0, column 76).


def _label_all(
    points: list[tuple[float, float, float]],
    config: LabelConfig | None = None,
    grid: GridSpec | None = None,
):
    grid = grid or GridSpec(0.5)
    pts = np.zeros((len(points), 4), np.float32)
    pts[:, :3] = points
    return kernel_label(pts, grid, np.ones(grid.shape, bool), config or LabelConfig())


def test_one_obstacle_return() -> None:
    # (10.25, 0.25): row floor(10.25 / 0.5) = 20, column floor(38.25 / 0.5) = 76, bin 27
    # (azimuth 1.397 deg); its ray (1.375 deg) climbs 0.246 m by x = 10.25: column 76.
    out = _label_all([(10.25, 0.25, 0.0)])
    assert np.argwhere(out["occupied"]).tolist() == [[20, 76]]
    assert np.argwhere(out["observed"]).tolist() == [[i, 76] for i in range(21)]
    states = out["states"]
    assert states[20, 76] == 3
    assert (states[:20, 76] == 2).all()
    assert np.count_nonzero(states == 1) == 120 * 152 - 21  # every other bin is empty
    assert out["counts"].tolist() == [0, 1, 0, 0]


def test_ray_beyond_the_grid_marks_its_whole_path() -> None:
    out = _label_all([(100.0, 0.3, 0.0)])
    assert not out["occupied"].any()
    assert np.argwhere(out["observed"]).tolist() == [[i, 76] for i in range(120)]


def test_ground_only_bin_ends_at_the_farthest_ground_return() -> None:
    out = _label_all([(5.2, 0.1, -2.0), (12.3, 0.2, -2.0), (8.0, 0.15, -2.0)])
    assert not out["occupied"].any()
    assert np.argwhere(out["observed"]).tolist() == [[i, 76] for i in range(25)]  # 12.3 m: row 24


def test_nearest_obstacle_occludes_ground_and_obstacles_behind() -> None:
    # one bin: ground at 5 m and 30 m, obstacles at 10 m and 20 m
    ret = [(5.0, 0.1, -2.0), (10.0, 0.2, 0.5), (20.0, 0.4, 0.5), (30.0, 0.6, -2.0)]
    out = _label_all(ret)
    states = out["states"]
    assert np.argwhere(out["observed"]).tolist() == [[i, 76] for i in range(21)]
    assert states[20, 76] == 3 and (states[:20, 76] == 2).all()
    assert states[40, 76] == 1  # occupied at 20 m, but behind the occluder: unknown
    assert states[60, 77] == 1
    out = _label_all(ret, LabelConfig(occluded_occupied_observed=True))
    assert out["states"][40, 76] == 3  # the option counts it as observed
    assert out["states"][60, 77] == 1  # ground behind the occluder stays unknown


def test_a_wall_shadows_the_cells_behind_it() -> None:
    # a wall at x = 20.1 m (row 40), y in [-5, 5], a return every centimetre (more than
    # one per 0.05 deg bin), ground returns in front of and behind it
    y = np.arange(-5.0, 5.0, 0.01)
    wall = np.c_[np.full(y.size, 20.1), y, np.zeros(y.size)]
    ground = np.array(
        [(x, yy, -2.0) for x in (8.0, 15.0, 30.0, 45.0) for yy in np.arange(-5, 5, 0.05)]
    )
    out = _label_all([tuple(p) for p in np.r_[wall, ground]])
    states = out["states"]
    grid = GridSpec(0.5)
    rows, cols = np.indices(grid.shape)
    centre_az = np.degrees(np.arctan2(-38 + (cols + 0.5) * 0.5, (rows + 0.5) * 0.5))
    inside = np.abs(centre_az) < 13.0  # the wall spans +-13.97 deg
    assert (states[inside & (rows < 40)] == 2).all()
    wall_cols = slice(math.floor(33 / 0.5), math.floor(43 / 0.5))
    assert (states[40, wall_cols] == 3).all()
    assert (states[inside & (rows > 40)] == 1).all()  # ground there, but behind the wall


def _march(
    directions: list[tuple[float, float]],
    t_end: list[float],
    grid: GridSpec,
    end_cell: list[int] | None = None,
):
    ccos = np.array([d[0] for d in directions])
    csin = np.array([d[1] for d in directions])
    end_r2 = np.array(t_end) ** 2
    n_cells = grid.height * grid.width
    cells = np.array(end_cell if end_cell is not None else [n_cells] * len(directions), np.int64)
    h, w = grid.shape
    got = march_rays(end_r2, cells, ccos, csin, grid.x_min_m, grid.y_min_m, grid.res_m, h, w)
    table = type("Directions", (), {"centre_cos": ccos, "centre_sin": csin})
    np.testing.assert_array_equal(got, ref_march(end_r2, cells, table, grid))
    return sorted(map(tuple, np.argwhere(got).tolist()))


UNIT_GRID = GridSpec(res_m=1.0, x_min_m=0.0, x_max_m=10.0, y_min_m=0.0, y_max_m=10.0)


def test_march_through_a_corner_steps_in_y_first() -> None:
    # direction (0.5, 0.5) crosses x = 1 and y = 1 at the same t = 2: y first
    assert _march([(0.5, 0.5)], [3.0], UNIT_GRID) == [(0, 0), (0, 1), (1, 1)]
    assert _march([(0.5, 0.5)], [1.9], UNIT_GRID) == [(0, 0)]


def test_march_crosses_a_boundary_exactly_at_the_end() -> None:
    # (0.5, 0.25) for t = 4 ends on the corner (2, 1): both crossings at t = 4 are taken
    assert _march([(0.5, 0.25)], [4.0], UNIT_GRID) == [(0, 0), (1, 0), (1, 1), (2, 1)]
    assert _march([(0.5, 0.25)], [3.999], UNIT_GRID) == [(0, 0), (1, 0)]


def test_march_marks_the_end_cell_and_clips_to_the_grid() -> None:
    # the end return's own cell is marked even off the ray; a ray into the grid from
    # outside starts at its entry cell; a ray only touching the grid marks nothing
    assert _march([(1.0, 0.0)], [2.5], UNIT_GRID, end_cell=[5 * 10 + 5]) == [
        (0, 0),
        (1, 0),
        (2, 0),
        (5, 5),
    ]
    shifted = GridSpec(res_m=1.0, x_min_m=3.0, x_max_m=6.0, y_min_m=-1.0, y_max_m=2.0)
    assert _march([(0.96, 0.28)], [100.0], shifted) == [(0, 1), (0, 2), (1, 2), (2, 2)]
    assert _march([(-0.6, 0.8)], [100.0], UNIT_GRID) == []
    assert _march([(0.0, 1.0)], [3.5], UNIT_GRID) == [(0, 0), (0, 1), (0, 2), (0, 3)]
    assert _march([(0.0, -1.0)], [3.5], UNIT_GRID) == []


def test_points_exactly_on_bin_boundaries_fall_in_the_bin_starting_there() -> None:
    # (cos, sin) of a boundary in float64 gives cross(b_k, p) == 0 exactly
    table = bin_table(0.05)
    k = np.arange(table.n_bins)
    for scale in (1.0, 4.0):
        points = np.zeros((k.size, 4))
        points[:, 0] = table.boundary_cos[:-1] * scale
        points[:, 1] = table.boundary_sin[:-1] * scale
        points[:, 2] = 1.0
        _, bin_key, _, _ = kernel_scan(points, GridSpec(0.5), LabelConfig())
        assert np.nonzero(bin_key[: table.n_bins] < np.inf)[0].tolist() == k.tolist()
        np.testing.assert_array_equal(ref_bins(points[:, 0], points[:, 1], table), k)


@pytest.mark.parametrize("z", [0.0, -2.0])
def test_equal_ranges_in_a_bin_go_to_the_smaller_cell(z: float) -> None:
    # 22^2 + 71^2 == 25^2 + 70^2 == 5525, both in the 70-80 deg bin of 10 deg bins
    grid = GridSpec(res_m=1.0, x_min_m=0.0, x_max_m=100.0, y_min_m=0.0, y_max_m=100.0)
    config = LabelConfig(bin_deg=10.0)
    for order in ([(25, 70), (22, 71)], [(22, 71), (25, 70)]):
        points = np.array([(x, y, z, 0.0) for x, y in order], np.float32)
        _, bin_key, bin_cell, _ = kernel_scan(points, grid, config)
        slot = 7 if z == 0.0 else 36 + 7
        assert bin_key[slot] == (5525.0 if z == 0.0 else -5525.0)
        assert bin_cell[slot] == 22 * 100 + 71
