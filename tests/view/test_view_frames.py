"""Frame selection, RD maps, point cells and the rig geometry of `rdbev view`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rdbev_data.config import RadarConfig
from rdbev_data.errors import DatasetError, EvalError
from rdbev_data.view import (
    ViewError,
    hfov_outline,
    open_view_source,
    parse_frame_range,
    point_cells,
    radar_quaternion_xyzw,
    rd_magnitude_db,
)
from rdbev_data.viz import rd_magnitude_db as viz_rd_db

from .conftest import GRID, RIG


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (None, range(10)),
        ("2:5", range(2, 5)),
        ("7:", range(7, 10)),
        (":3", range(3)),
        ("-2:", range(8, 10)),
        ("0:99", range(10)),
    ],
)
def test_frame_ranges(text: str | None, expected: range) -> None:
    assert list(parse_frame_range(text, 10)) == list(expected)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("5", "must look like A:B"),
        ("a:b", "must look like A:B"),
        ("1:2:3", "must look like"),
        ("5:5", "selects no frame"),
        ("12:", "selects no frame"),
    ],
)
def test_bad_frame_ranges(text: str, match: str) -> None:
    with pytest.raises(ViewError, match=match):
        parse_frame_range(text, 10)


def test_rd_db_of_one_rx_is_vizs_and_the_mean_is_over_magnitudes() -> None:
    rng = np.random.default_rng(3)
    cube = rng.integers(-500, 500, size=(2, 3, 6, 8, 2), dtype=np.int16)
    one = rd_magnitude_db(cube, rx=2)
    assert one.shape == (2, 6, 8) and one.dtype == np.float32
    for chirp in range(2):
        np.testing.assert_array_equal(one[chirp], viz_rd_db(cube, chirp=chirp, rx=2))
    mean = rd_magnitude_db(cube)
    mag = np.abs(cube[..., 0].astype(np.float64) + 1j * cube[..., 1]).mean(axis=1)
    ref = 20 * np.log10(np.roll(mag, 4, axis=-1) + 1)
    ref -= ref.max(axis=(1, 2), keepdims=True)
    np.testing.assert_allclose(mean, ref, atol=1e-4)
    assert (mean.max(axis=(1, 2)) == 0).all()


def test_point_cells_match_a_loop() -> None:
    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.uniform(-10, 70, 200), rng.uniform(-45, 45, 200)]).astype(np.float32)
    rows, cols = point_cells(pts, GRID)
    for (x, y), r, c in zip(pts, rows, cols, strict=True):
        i, j = int(np.floor(x / GRID.res_m)), int(np.floor((y + 38) / GRID.res_m))
        if 0 <= i < GRID.height and 0 <= j < GRID.width:
            assert (r, c) == (i, j)
        else:
            assert (r, c) == (-1, -1)


def test_quaternion_is_the_rigs_rotation() -> None:
    radar = RadarConfig(roll_deg=5.0, pitch_deg=-3.0, yaw_deg=40.0)
    x, y, z, w = radar_quaternion_xyzw(radar)
    assert x * x + y * y + z * z + w * w == pytest.approx(1.0)
    # rotating the x axis by the quaternion gives the boresight of Rz(yaw) Ry(pitch)
    v = np.array([1.0, 0.0, 0.0])
    u = np.array([x, y, z])
    rotated = v + 2 * w * np.cross(u, v) + 2 * np.cross(u, np.cross(u, v))
    p, yaw = np.radians(-3.0), np.radians(40.0)
    expected = [np.cos(yaw) * np.cos(p), np.sin(yaw) * np.cos(p), -np.sin(p)]
    np.testing.assert_allclose(rotated, expected, atol=1e-12)


def test_hfov_outline_is_closed_at_ground_height() -> None:
    outline = hfov_outline(RIG.radar, -1.9)
    assert outline.dtype == np.float32 and outline.shape[1] == 3
    np.testing.assert_array_equal(outline[0], outline[-1])
    assert (outline[:, 2] == np.float32(-1.9)).all()
    ranges = np.hypot(outline[1:-1, 0] - 1.5, outline[1:-1, 1] - 0.4)
    np.testing.assert_allclose(ranges, RIG.radar.max_range_m, rtol=1e-5)


def test_request_errors(view_dataset: Path, view_preds: tuple[Path, Path], tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no sequence 'seq-z'"):
        open_view_source(view_dataset, "seq-z")
    with pytest.raises(ViewError, match="--rx 3 is not an rx"):
        open_view_source(view_dataset, "seq-a", res=2.0, rx=3)
    with pytest.raises(ViewError, match="point colours 'rainbow'"):
        open_view_source(view_dataset, "seq-a", point_colours="rainbow")
    with pytest.raises(ViewError, match="--res -1"):
        open_view_source(view_dataset, "seq-a", res=-1)
    with pytest.raises(EvalError, match="resolution 2.0 m, not 0.5 m"):
        open_view_source(view_dataset, "seq-a", preds=[view_preds[0]])
    with pytest.raises(EvalError, match="no predictions store here"):
        open_view_source(view_dataset, "seq-a", res=2.0, preds=[tmp_path / "none.zarr"])


def test_store_names_are_unique(view_dataset: Path, view_preds: tuple[Path, Path]) -> None:
    source = open_view_source(view_dataset, "seq-a", res=2.0, preds=[view_preds[0], view_preds[0]])
    assert source.scene.prediction_names == ("energy", "energy-2")
    assert source.scene.prediction_methods == ("Range-energy projection",) * 2


def test_a_rig_that_cannot_be_beamformed_leaves_the_maps_out(view_dataset: Path) -> None:
    from dataclasses import replace

    from rdbev_data.store import open_dataset

    ds = open_dataset(view_dataset)
    ds.__dict__["rig"] = replace(ds.rig, radar=replace(ds.rig.radar, rx_positions_m=(0.0,) * 3))
    source = open_view_source(ds, "seq-a", res=2.0)
    assert source.scene.azimuth_deg is None
    assert any("range-azimuth maps left out" in n and "rx_positions_m" in n for n in source.notes)
    frame = source.read(0)
    assert frame.range_azimuth is None and frame.power_bev is None
    assert (
        open_view_source(view_dataset, "seq-a", res=2.0, beamform=False).scene.azimuth_deg is None
    )
