"""Radar HFOV mask, polar grid and the arc of bins that can reach the HFOV."""

from __future__ import annotations

import numpy as np
import pytest
from support.labels import random_cloud

from rdbev_data.config import GridSpec, LabelConfig, RadarConfig
from rdbev_data.errors import LabelError
from rdbev_data.labels import (
    FrameLabeler,
    bin_table,
    hfov_arc,
    hfov_mask,
    label_frame,
    radar_polar_grid,
)

from .reference import ref_bins, ref_hfov

RIGS = [
    RadarConfig(),
    RadarConfig(x_m=0.5, y_m=-0.8, yaw_deg=25.0, hfov_deg=50.0),
    RadarConfig(x_m=-3.0, y_m=2.0, yaw_deg=-90.0, hfov_deg=120.0),
    RadarConfig(x_m=0.0, y_m=0.0, yaw_deg=0.0, hfov_deg=180.0),
]


@pytest.mark.parametrize("radar", RIGS, ids=lambda r: f"{r.x_m},{r.y_m},{r.yaw_deg},{r.hfov_deg}")
def test_hfov_matches_cell_by_cell_reference(radar: RadarConfig) -> None:
    grid = GridSpec(0.5)
    mask = hfov_mask(grid, radar)
    range_m, azimuth_deg = radar_polar_grid(grid, radar)
    want_mask, want_range, want_azimuth = ref_hfov(grid, radar)
    assert mask.dtype == np.bool_ and mask.shape == grid.shape
    np.testing.assert_allclose(range_m, want_range, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(azimuth_deg, want_azimuth, rtol=0, atol=1e-9)
    clear = np.abs(np.abs(want_azimuth) - radar.hfov_deg / 2) > 1e-9
    np.testing.assert_array_equal(mask[clear], want_mask[clear])


def test_default_hfov_is_a_symmetric_64_degree_wedge_from_the_radar() -> None:
    grid = GridSpec(0.5)
    mask = hfov_mask(grid, RadarConfig())
    np.testing.assert_array_equal(mask, mask[:, ::-1])
    # the radar sits at x = 1.2 m: row 2's centres (x = 1.25) are 78 deg off at y = 0.25;
    # row 3 (x = 1.75) holds the apex, the two cells at y = +-0.25 (24 deg)
    assert not mask[:3].any() and mask[3, 75:77].all() and mask[3].sum() == 2
    # at x = 51.25 m (row 102) the wedge is +-50.05 * tan(32 deg) = +-31.27 m wide
    row = np.nonzero(mask[102])[0]
    y_centres = -38 + (row + 0.5) * 0.5
    assert y_centres.min() == pytest.approx(-31.25) and y_centres.max() == pytest.approx(31.25)
    range_m, azimuth_deg = radar_polar_grid(grid, RadarConfig())
    assert range_m[102, 76] == pytest.approx(np.hypot(50.05, 0.25))
    assert azimuth_deg[102, 76] == pytest.approx(np.degrees(np.arctan2(0.25, 50.05)))
    assert azimuth_deg[102, 100] > 0  # to the left (y > 0) is positive


def test_hfov_arc_holds_every_bin_that_reaches_an_hfov_cell() -> None:
    rng = np.random.default_rng(4)
    table = bin_table(0.05)
    for radar in RIGS[:2]:
        grid = GridSpec(0.35)
        mask = hfov_mask(grid, radar)
        arc = hfov_arc(grid, mask, table)
        assert arc is not None
        first, last = arc
        length = (last - first) % table.n_bins + 1
        assert length < table.n_bins / 2
        rows, cols = np.nonzero(mask)
        pick = rng.integers(0, rows.size, 50_000)
        # points anywhere inside HFOV cells, corners included
        x = grid.x_min_m + (rows[pick] + rng.uniform(0, 1, pick.size)) * grid.res_m
        y = grid.y_min_m + (cols[pick] + rng.uniform(0, 1, pick.size)) * grid.res_m
        corners = np.array(
            [
                (grid.x_min_m + (r + a) * grid.res_m, grid.y_min_m + (c + b) * grid.res_m)
                for r, c in zip(rows[:500], cols[:500], strict=True)
                for a in (0, 1)
                for b in (0, 1)
            ]
        )
        x, y = np.r_[x, corners[:, 0]], np.r_[y, corners[:, 1]]
        k = ref_bins(x, y, table)
        assert np.all((k - first) % table.n_bins < length)


def test_hfov_arc_is_none_when_the_hfov_surrounds_the_lidar() -> None:
    table = bin_table(0.05)
    grid = GridSpec(0.5, x_min_m=-10.0)
    # the radar 3 m behind the LiDAR: the cell holding the origin is in the HFOV
    assert hfov_arc(grid, hfov_mask(grid, RadarConfig(x_m=-3.0)), table) is None
    # 180 deg from the LiDAR's own position: half the circle
    assert hfov_arc(GridSpec(0.5), hfov_mask(GridSpec(0.5), RIGS[3]), table) is None
    assert hfov_arc(grid, np.zeros(grid.shape, bool), table) is None
    labeler = FrameLabeler(grid, RadarConfig(x_m=-3.0))
    assert labeler.arc == (-1, -1)


def test_labeler_reuses_a_given_mask_and_checks_its_shape() -> None:
    grid = GridSpec(0.5)
    points = random_cloud(np.random.default_rng(0), 2000)
    mask = np.zeros(grid.shape, bool)
    mask[10:20, 70:80] = True
    states = label_frame(points, grid, RadarConfig(), LabelConfig(), hfov_mask=mask)
    assert (states[~mask] == 0).all() and (states[mask] > 0).all()
    with pytest.raises(
        LabelError, match=r"hfov_mask has shape \(3, 4\) but the grid at 0.5 m is \(120, 152\)"
    ):
        label_frame(points, grid, RadarConfig(), LabelConfig(), hfov_mask=np.ones((3, 4), bool))


@pytest.mark.parametrize(
    ("points", "message"),
    [
        (np.zeros((5, 2), np.float32), r"points must be an array \(N, 4\).*got shape \(5, 2\)"),
        (np.zeros(5, np.float32), r"got shape \(5,\)"),
        ([[1.0, 2.0, 3.0, 4.0]], r"got shape None"),
        (
            np.zeros((5, 4), np.int32),
            r"points must be float32 \(or float64\), got dtype 'int32'",
        ),
        (np.zeros((5, 4), np.float16), r"got dtype 'float16'"),
    ],
)
def test_label_frame_rejects_bad_points(points, message: str) -> None:
    with pytest.raises(LabelError, match=message):
        label_frame(points, GridSpec(0.5), RadarConfig(), LabelConfig())


def test_label_frame_takes_float64_and_big_endian_points() -> None:
    points = random_cloud(np.random.default_rng(1), 3000)
    grid = GridSpec(0.5)
    want = label_frame(points, grid, RadarConfig())
    np.testing.assert_array_equal(label_frame(points.astype(np.float64), grid, RadarConfig()), want)
    np.testing.assert_array_equal(label_frame(points.astype(">f4"), grid, RadarConfig()), want)
    np.testing.assert_array_equal(
        label_frame(np.asfortranarray(points[:, :3]), grid, RadarConfig()), want
    )


def test_label_frame_of_an_empty_cloud_is_all_unknown_in_the_hfov() -> None:
    grid = GridSpec(0.5)
    states = label_frame(np.zeros((0, 4), np.float32), grid, RadarConfig())
    mask = hfov_mask(grid, RadarConfig())
    assert (states[mask] == 1).all() and (states[~mask] == 0).all()
