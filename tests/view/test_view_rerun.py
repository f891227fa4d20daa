"""The .rrd written by `rdbev view`, read back with Rerun's own chunk reader."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from support.recordings import grid_map_array, read_rrd, tensor_array

from rdbev_data import beamform as bf
from rdbev_data.store import open_dataset
from rdbev_data.view import rd_magnitude_db, write_view
from rdbev_data.viz import STATE_COLOURS

from .conftest import GRID, RIG, write_recording

pytest.importorskip("rerun")
# the recordings have no footer on purpose (rdbev_data.view._rerun)
pytestmark = pytest.mark.filterwarnings("ignore:RRD file has no footer")

PER_FRAME = {
    "/world/lidar/points": "lidar",
    "/world/lidar/labels": "lidar",
    "/frame/offset_ms": "lidar",
    "/log": "lidar",
    "/radar/rd": "radar",
    "/world/lidar/predictions/energy": "radar",
    "/world/lidar/predictions/model": "radar",
    "/radar/range_azimuth": "radar",
    "/world/lidar/radar_power": "radar",
}
STATIC = {"/world", "/world/lidar", "/world/lidar/radar", "/world/lidar/hfov"}


@pytest.fixture(scope="module")
def recording(
    view_dataset: Path, view_preds: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, object]:
    return write_recording(view_dataset, view_preds, tmp_path_factory, ".rrd", "2:6")


def _cell_of_pixel(r: int, c: int, n_rows: int) -> tuple[int, int]:
    """The label cell (i, j) under grid-map pixel (r, c): column c spans x from
    x_min + c res, row r spans y down from the map's top edge y_min + n_rows res."""
    x = GRID.x_min_m + (c + 0.5) * GRID.res_m
    y = GRID.y_min_m + (n_rows - r - 0.5) * GRID.res_m
    return math.floor((x - GRID.x_min_m) / GRID.res_m), math.floor((y - GRID.y_min_m) / GRID.res_m)


def test_entities_rows_and_timelines(view_dataset: Path, recording: tuple[Path, object]) -> None:
    path, report = recording
    entities = read_rrd(path)
    assert STATIC | set(PER_FRAME) <= set(entities)
    assert all(entities[e].static for e in STATIC)
    seq = open_dataset(view_dataset).sequence("seq-a")
    times = {"lidar": seq.lidar_time_ns[2:6].tolist(), "radar": seq.radar_time_ns[2:6].tolist()}
    for entity, sensor in PER_FRAME.items():
        rows = entities[entity]
        assert not rows.static
        assert rows.frame == [2, 3, 4, 5], entity
        assert rows.time_ns == times[sensor], entity
    assert report.messages["/world/lidar/points"] == 4  # type: ignore[attr-defined]
    offsets = [v[0] for v in entities["/frame/offset_ms"].columns["Scalars:scalars"]]
    np.testing.assert_allclose(offsets, (np.array(times["radar"]) - times["lidar"]) / 1e6)
    text = entities["/log"].columns["TextLog:text"][0][0]
    assert text.startswith("seq-a (val) frame 2:")


def test_label_grid_matches_the_dataset(view_dataset: Path, recording: tuple[Path, object]) -> None:
    rows = read_rrd(recording[0])["/world/lidar/labels"]
    states = open_dataset(view_dataset).sequence("seq-a").labels("2.0")
    for k, index in enumerate(rows.frame):
        image = grid_map_array(rows, k)
        assert image.shape == (GRID.width, GRID.height, 3)
        state = np.asarray(states[index])
        for r in range(image.shape[0]):
            for c in range(image.shape[1]):
                i, j = _cell_of_pixel(r, c, image.shape[0])
                assert tuple(image[r, c]) == tuple(STATE_COLOURS[state[i, j]])
    corner = rows.columns["GridMap:translation"][0][0]
    assert corner == pytest.approx([GRID.x_min_m, GRID.y_min_m, -RIG.lidar.height_m])
    assert rows.columns["GridMap:cell_size"][0][0] == GRID.res_m


def test_prediction_grids_match_the_stores(
    view_preds: tuple[Path, Path], recording: tuple[Path, object]
) -> None:
    from rdbev_data.eval import open_predictions

    entities = read_rrd(recording[0])
    for store in view_preds:
        rows = entities[f"/world/lidar/predictions/{store.stem}"]
        probs = open_predictions(store).probs("seq-a")
        image = grid_map_array(rows, 1)  # frame 3
        assert image.dtype == np.float32
        expected = np.asarray(probs[3])
        got = np.empty_like(expected)
        for r in range(image.shape[0]):
            for c in range(image.shape[1]):
                got[_cell_of_pixel(r, c, image.shape[0])] = image[r, c]
        np.testing.assert_array_equal(got, expected)


def test_points_rd_and_rig_frames(view_dataset: Path, recording: tuple[Path, object]) -> None:
    entities = read_rrd(recording[0])
    seq = open_dataset(view_dataset).sequence("seq-a")
    points = entities["/world/lidar/points"]
    for k, index in enumerate(points.frame):
        np.testing.assert_array_equal(
            np.array(points.columns["Points3D:positions"][k], np.float32), seq.points(index)[:, :3]
        )
    rd = entities["/radar/rd"]
    values, names = tensor_array(rd, 0)
    assert names == ["chirp", "range", "doppler"]
    np.testing.assert_allclose(values, rd_magnitude_db(seq.cube(2)), atol=0.05)
    radar = entities["/world/lidar/radar"].columns
    assert radar["Transform3D:translation"][0][0] == pytest.approx([1.5, 0.4, -1.3])
    qx, qy, qz, qw = radar["Transform3D:quaternion"][0][0]
    rotation = np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
            [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
            [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )
    r, p, y = np.radians([-1.0, 2.0, 10.0])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    np.testing.assert_allclose(rotation, rz @ ry @ rx, atol=1e-6)
    outline = np.array(entities["/world/lidar/hfov"].columns["LineStrips3D:strips"][0][0])
    bearings = np.degrees(np.arctan2(outline[1:-1, 1] - 0.4, outline[1:-1, 0] - 1.5))
    assert bearings.min() == pytest.approx(10.0 - 32.0, abs=1e-3)
    assert bearings.max() == pytest.approx(10.0 + 32.0, abs=1e-3)


def test_rx_selection_and_sequence_without_labels(view_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "b.rrd"
    report = write_view(view_dataset, "seq-b", out, res=2.0, rx=1)
    entities = read_rrd(out)
    assert "/world/lidar/labels" not in entities
    assert report.point_colours == "height" and not report.labels and report.notes
    seq = open_dataset(view_dataset).sequence("seq-b")
    values, _ = tensor_array(entities["/radar/rd"], 2)
    np.testing.assert_allclose(values, rd_magnitude_db(seq.cube(2), rx=1), atol=0.05)
    assert entities["/radar/rd"].frame == [0, 1, 2]


def test_range_azimuth_maps_are_the_beamformers(
    view_dataset: Path, recording: tuple[Path, object]
) -> None:
    entities = read_rrd(recording[0])
    seq = open_dataset(view_dataset).sequence("seq-a")
    radar = RIG.radar
    azimuth = bf.azimuth_grid(radar)
    power = bf.range_azimuth_power(seq.cube(4), bf.steering_vectors(radar, azimuth), [0, 1])
    expected = bf.normalise_power(power, bf.leakage_gates(radar))
    values, names = tensor_array(entities["/radar/range_azimuth"], 2)  # frame 4
    assert names == ["range", "azimuth"] and values.shape == (radar.n_range, azimuth.size)
    np.testing.assert_array_equal(values, expected)
    bev = bf.sample_bev(expected, bf.bev_sampler(GRID, radar, azimuth, radar.n_range))
    image = grid_map_array(entities["/world/lidar/radar_power"], 2)
    got = np.empty_like(bev)
    for r in range(image.shape[0]):
        for c in range(image.shape[1]):
            got[_cell_of_pixel(r, c, image.shape[0])] = image[r, c]
    np.testing.assert_array_equal(got, bev)
    props = entities["/__properties/rdbev"].columns
    np.testing.assert_allclose(props["azimuth_deg"][0], np.degrees(azimuth))
    assert props["chirp_labels"][0] == ["A", "B"]
