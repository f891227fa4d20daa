"""Properties of the labels (hypothesis): order independence, occlusion, HFOV."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from support.labels import kernel_label, kernel_scan

from rdbev_data.config import GridSpec, LabelConfig, RadarConfig
from rdbev_data.labels import FrameLabeler, bin_table, hfov_mask, march_rays, ray_ends

GRID = GridSpec(0.5)
ALL = np.ones(GRID.shape, bool)
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

coordinate = st.floats(-70, 70, width=32)
height = st.one_of(st.floats(-2.25, -1.75, width=32), st.floats(-1.5, 2.0, width=32))


@st.composite
def clouds(draw: st.DrawFn, max_points: int = 200) -> np.ndarray:
    n = draw(st.integers(1, max_points))
    xy = draw(arrays(np.float32, (n, 2), elements=coordinate))
    z = draw(arrays(np.float32, (n,), elements=height))
    return np.c_[xy, z, np.zeros(n, np.float32)].astype(np.float32)


def _cell(grid: GridSpec, x: float, y: float) -> tuple[int, int] | None:
    i, j = (
        int(np.floor((x - grid.x_min_m) / grid.res_m)),
        int(np.floor((y - grid.y_min_m) / grid.res_m)),
    )
    return (i, j) if 0 <= i < grid.height and 0 <= j < grid.width else None


def _ends(points: np.ndarray, config: LabelConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    _, bin_key, bin_cell, _ = kernel_scan(points, GRID, config)
    end_r2, end_cell = ray_ends(bin_key, bin_cell)
    return end_r2, end_cell, bin_key


@SETTINGS
@given(clouds(), st.randoms(use_true_random=False), st.booleans())
def test_labels_do_not_depend_on_point_order(points: np.ndarray, rnd, occluded: bool) -> None:
    config = LabelConfig(occluded_occupied_observed=occluded)
    order = list(range(points.shape[0]))
    rnd.shuffle(order)
    a = kernel_label(points, GRID, ALL, config)
    b = kernel_label(points[order], GRID, ALL, config)
    for name in ("states", "occupied", "observed"):
        np.testing.assert_array_equal(a[name], b[name])


def _beyond_the_end(
    data: st.DataObject, points: np.ndarray, config: LabelConfig, occluded_only: bool = False
) -> tuple[int, np.ndarray, float]:
    """A bin with a ray (ended by an obstacle if ``occluded_only``) and a return q on its
    centre line beyond the ray's end."""
    end_r2, _, bin_key = _ends(points, config)
    n = end_r2.shape[0]
    rays = np.nonzero(bin_key[:n] < np.inf)[0] if occluded_only else np.nonzero(end_r2 >= 0)[0]
    assume(rays.size > 0)
    k = int(data.draw(st.sampled_from(rays.tolist())))
    t_end = float(np.sqrt(end_r2[k]))
    t_q = data.draw(st.floats(t_end * 1.001 + 0.01, 120.0))
    table = bin_table(config.bin_deg)
    z = data.draw(height)
    q = np.array([[t_q * table.centre_cos[k], t_q * table.centre_sin[k], z, 0.0]], np.float32)
    return k, q, t_end


def _path_before_end(k: int, t_end: float, config: LabelConfig) -> np.ndarray:
    """Cells of bin k's ray before the cell holding its end (bool (H, W))."""
    table = bin_table(config.bin_deg)
    n = table.n_bins
    end_r2 = np.full(n, -1.0)
    end_r2[k] = t_end**2
    end_cell = np.full(n, GRID.height * GRID.width, np.int64)
    path = march_rays(
        end_r2,
        end_cell,
        table.centre_cos,
        table.centre_sin,
        GRID.x_min_m,
        GRID.y_min_m,
        GRID.res_m,
        *GRID.shape,
    )
    path = path.astype(bool)
    end = _cell(GRID, t_end * table.centre_cos[k], t_end * table.centre_sin[k])
    if end is not None:
        path[end] = False
    return path


@SETTINGS
@given(clouds(), st.data())
def test_a_return_beyond_a_rays_end_never_changes_the_cells_before_it(
    points: np.ndarray, data: st.DataObject
) -> None:
    config = LabelConfig()
    k, q, t_end = _beyond_the_end(data, points, config)
    before = kernel_label(points, GRID, ALL, config)["states"]
    after = kernel_label(np.r_[points, q], GRID, ALL, config)["states"]
    path = _path_before_end(k, t_end, config)
    np.testing.assert_array_equal(before[path], after[path])


@SETTINGS
@given(clouds(), st.data(), st.booleans())
def test_a_return_behind_an_occluder_makes_nothing_behind_it_observable(
    points: np.ndarray, data: st.DataObject, occluded: bool
) -> None:
    config = LabelConfig(occluded_occupied_observed=occluded)
    _, q, _ = _beyond_the_end(data, points, config, occluded_only=True)
    before = kernel_label(points, GRID, ALL, config)
    after = kernel_label(np.r_[points, q], GRID, ALL, config)
    # the rays are unchanged: nothing new is observed ...
    np.testing.assert_array_equal(before["observed"], after["observed"])
    # ... and only q's own cell can change state
    changed = np.argwhere(before["states"] != after["states"]).tolist()
    cell = _cell(GRID, float(q[0, 0]), float(q[0, 1]))
    assert changed in ([], [list(cell)] if cell else [])
    if cell is not None and q[0, 2] >= config.ground_z_m:
        seen = before["observed"][cell] or occluded
        assert after["states"][cell] == (3 if seen else 1)


radars = st.builds(
    RadarConfig,
    x_m=st.floats(-5, 30),
    y_m=st.floats(-20, 20),
    yaw_deg=st.floats(-180, 180),
    hfov_deg=st.floats(1, 180),
)


@SETTINGS
@given(clouds(max_points=400), radars, st.sampled_from([0.5, 1.3]), st.booleans())
def test_cells_outside_the_hfov_are_always_0(
    points: np.ndarray, radar: RadarConfig, res: float, occluded: bool
) -> None:
    grid = GridSpec(res)
    config = LabelConfig(occluded_occupied_observed=occluded)
    mask = hfov_mask(grid, radar)
    states = FrameLabeler(grid, radar, config).label(points)
    assert (states[~mask] == 0).all()
    assert (states[mask] > 0).all()
    # skipping the bins that cannot reach the HFOV changes nothing
    everything = FrameLabeler(grid, radar, config, hfov_only=False)
    np.testing.assert_array_equal(states, everything.label(points))
