"""Ground removal: height threshold (default) and the RANSAC plane option."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rdbev_data.config import GridSpec, LabelConfig, RadarConfig
from rdbev_data.labels import FrameLabeler, fit_ground_plane, ground_mask, ground_model

GRID = GridSpec(0.5)
BOXES = [((12.0, 14.0), (-3.0, -1.0)), ((25.0, 26.5), (4.0, 6.0)), ((40.0, 43.0), (-10.0, -8.0))]


def tilted_scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground rising 4 deg forward and 2 deg to the left, 1.9 m below the LiDAR at the
    origin; three 1.5 m tall boxes standing on it.  Returns (points, is_box, plane)."""
    pitch, roll = math.radians(4.0), math.radians(2.0)

    def ground_z(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return -1.9 + x * math.tan(pitch) + y * math.tan(roll)

    n = 60_000
    gx, gy = rng.uniform(0, 60, n), rng.uniform(-38, 38, n)
    gz = ground_z(gx, gy) + rng.normal(0, 0.02, n)
    boxes = []
    for (x0, x1), (y0, y1) in BOXES:
        m = 3000
        bx, by = rng.uniform(x0, x1, m), rng.uniform(y0, y1, m)
        boxes.append(np.c_[bx, by, ground_z(bx, by) + rng.uniform(0.5, 1.5, m)])
    box = np.concatenate(boxes)
    points = np.zeros((n + box.shape[0], 4), np.float32)
    points[:n, :3] = np.c_[gx, gy, gz]
    points[n:, :3] = box
    is_box = np.r_[np.zeros(n, bool), np.ones(box.shape[0], bool)]
    normal = np.array([-math.tan(pitch), -math.tan(roll), 1.0])
    plane = np.r_[normal, 1.9] / np.linalg.norm(normal)
    return points, is_box, plane


def test_height_rule_is_z_below_ground_z() -> None:
    points = np.array(
        [[5, 0, -1.5, 0], [5, 0, -1.25, 0], [5, 0, -1.5000001, 0], [5, 0, np.nan, 0]], np.float32
    )
    model = ground_model(points, LabelConfig(ground_z_m=-1.5))
    assert model.method == "height" and model.threshold_m == -1.5
    assert ground_mask(points, model.plane, model.threshold_m).tolist() == [
        False,
        False,
        True,
        False,
    ]


def test_plane_fit_recovers_a_tilted_ground() -> None:
    points, is_box, plane = tilted_scene(np.random.default_rng(0))
    fitted = fit_ground_plane(points, 0.2)
    assert fitted is not None
    angle = math.degrees(math.acos(min(1.0, float(fitted[:3] @ plane[:3]))))
    assert angle < 0.5 and fitted[3] == pytest.approx(plane[3], abs=0.05)
    # deterministic: the same plane every time
    np.testing.assert_array_equal(fitted, fit_ground_plane(points, 0.2))
    model = ground_model(points, LabelConfig(ground="plane", plane_distance_m=0.2))
    assert model.method == "plane" and model.threshold_m == 0.2
    is_ground = ground_mask(points, model.plane, model.threshold_m)
    assert is_ground[~is_box].mean() > 0.999
    assert not is_ground[is_box].any()


def _box_cells() -> np.ndarray:
    cells = np.zeros(GRID.shape, bool)
    for (x0, x1), (y0, y1) in BOXES:
        cells[
            int(x0 / 0.5) : math.ceil(x1 / 0.5), int((y0 + 38) / 0.5) : math.ceil((y1 + 38) / 0.5)
        ] = True
    return cells


def test_plane_ground_labels_only_the_boxes_on_a_tilted_road() -> None:
    points, _, _ = tilted_scene(np.random.default_rng(1))
    plane = FrameLabeler(GRID, RadarConfig(), LabelConfig(ground="plane")).label_detail(points)
    assert plane.ground.method == "plane"
    occupied = plane.occupied.astype(bool)
    assert occupied.any() and not (occupied & ~_box_cells()).any()
    # the height rule sees the rising road as obstacles
    height = FrameLabeler(GRID, RadarConfig(), LabelConfig()).label_detail(points)
    assert (height.occupied.astype(bool) & ~_box_cells()).sum() > 1000
    # the near box (12-14 m, y -3..-1) is inside the HFOV and occupied; behind it, unknown
    assert (plane.states[24:28, 70:74] == 3).any()
    # (x 21-25 m at y = -3.75 m is 8-10 deg right, in the box's shadow of 4-14 deg)
    assert (plane.states[42:50, 68] == 1).all()


def test_plane_fit_falls_back_to_the_height_rule_and_counts_it() -> None:
    rng = np.random.default_rng(2)
    wall = np.zeros((5000, 4), np.float32)  # only a vertical wall: no road plane
    wall[:, 0] = 15.0 + rng.normal(0, 0.01, 5000)
    wall[:, 1] = rng.uniform(-10, 10, 5000)
    wall[:, 2] = rng.uniform(-2, 3, 5000)
    assert fit_ground_plane(wall, 0.2) is None
    assert fit_ground_plane(wall[:2], 0.2) is None
    labeler = FrameLabeler(GRID, RadarConfig(), LabelConfig(ground="plane", ground_z_m=-1.5))
    detail = labeler.label_detail(wall)
    assert detail.ground.method == "height-fallback" and detail.ground.threshold_m == -1.5
    labeler.label(wall)
    assert labeler.counters.plane_fallbacks == 2 and labeler.counters.frames == 2
    assert labeler.counters.points == 10_000
