"""The .mcap written by `rdbev view`, read back with the `mcap` reader and the Foxglove
schemas embedded in the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support.recordings import grid_field, read_mcap

from rdbev_data import beamform as bf
from rdbev_data.eval import open_predictions
from rdbev_data.store import open_dataset
from rdbev_data.view import OUTSIDE_GRID, rd_magnitude_db

from .conftest import GRID, RIG, write_recording

pytest.importorskip("foxglove")
pytest.importorskip("mcap_protobuf")

SCHEMAS = {
    "/tf": "foxglove.FrameTransforms",
    "/hfov": "foxglove.SceneUpdate",
    "/lidar/points": "foxglove.PointCloud",
    "/labels": "foxglove.Grid",
    "/predictions/energy": "foxglove.Grid",
    "/predictions/model": "foxglove.Grid",
    "/radar/rd/A": "foxglove.RawImage",
    "/radar/rd/B": "foxglove.RawImage",
    "/radar/range_azimuth": "foxglove.RawImage",
    "/radar/power_bev": "foxglove.Grid",
    "/frame": "rdbev.Frame",
    "/log": "foxglove.Log",
}
LIDAR_TIMED = {"/lidar/points", "/labels", "/frame", "/log"}
RADAR_TIMED = {
    "/radar/rd/A",
    "/radar/rd/B",
    "/radar/range_azimuth",
    "/radar/power_bev",
    "/predictions/energy",
    "/predictions/model",
}


@pytest.fixture(scope="module")
def recording(
    view_dataset: Path, view_preds: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, object]:
    return write_recording(view_dataset, view_preds, tmp_path_factory, ".mcap", "1:5")


def test_topics_schemas_counts_and_times(
    view_dataset: Path, recording: tuple[Path, object]
) -> None:
    import foxglove.messages as fm

    path, report = recording
    messages, summary, metadata = read_mcap(path)
    channels = {c.topic: c for c in summary.channels.values()}
    assert {t: summary.schemas[c.schema_id].name for t, c in channels.items()} == SCHEMAS
    for topic, channel in channels.items():
        schema = summary.schemas[channel.schema_id]
        if schema.name.startswith("foxglove."):
            own = getattr(fm, schema.name.removeprefix("foxglove.")).get_schema()
            assert (schema.encoding, schema.data) == (own.encoding, own.data), topic
    counts = {t: summary.statistics.channel_message_counts[c.id] for t, c in channels.items()}
    assert counts == {t: 1 if t in ("/tf", "/hfov") else 4 for t in SCHEMAS}
    assert counts == report.messages  # type: ignore[attr-defined]
    seq = open_dataset(view_dataset).sequence("seq-a")
    lidar, radar = seq.lidar_time_ns[1:5].tolist(), seq.radar_time_ns[1:5].tolist()
    for topic in SCHEMAS:
        times = [m.log_time for m in messages if m.topic == topic]
        if topic in LIDAR_TIMED:
            assert times == lidar, topic
        elif topic in RADAR_TIMED:
            assert times == radar, topic
        else:
            assert times == [min(lidar[0], radar[0])], topic
    frames = [m.message for m in messages if m.topic == "/frame"]
    assert [f["index"] for f in frames] == [1, 2, 3, 4]
    assert [f["split"] for f in frames] == ["val"] * 4
    np.testing.assert_allclose(
        [f["offset_ms"] for f in frames], (np.array(radar) - np.array(lidar)) / 1e6
    )
    assert metadata["rdbev"]["sequence"] == "seq-a" and metadata["rdbev"]["first_frame"] == "1"


def test_label_and_prediction_grids(
    view_dataset: Path, view_preds: tuple[Path, Path], recording: tuple[Path, object]
) -> None:
    messages, _, _ = read_mcap(recording[0])
    labels = [m.message for m in messages if m.topic == "/labels"]
    states = open_dataset(view_dataset).sequence("seq-a").labels("2.0")
    for k, grid in enumerate(labels):
        assert grid.frame_id == "lidar" and grid.column_count == GRID.height
        assert (grid.cell_size.x, grid.cell_size.y) == (GRID.res_m, GRID.res_m)
        position = grid.pose.position
        assert (position.x, position.y, position.z) == pytest.approx(
            (GRID.x_min_m, GRID.y_min_m, -RIG.lidar.height_m)
        )
        # row r of a Foxglove grid is y cell r, column c is x cell c
        np.testing.assert_array_equal(grid_field(grid, "state").T, states[k + 1])
    for store in view_preds:
        grid = [m.message for m in messages if m.topic == f"/predictions/{store.stem}"][2]
        probs = open_predictions(store).probs("seq-a")
        np.testing.assert_array_equal(grid_field(grid, "probability").T, probs[3])


def test_points_and_rd_images(view_dataset: Path, recording: tuple[Path, object]) -> None:
    from matplotlib import colormaps

    messages, _, _ = read_mcap(recording[0])
    seq = open_dataset(view_dataset).sequence("seq-a")
    cloud = [m.message for m in messages if m.topic == "/lidar/points"][0]
    fields = {f.name: f.offset for f in cloud.fields}
    raw = np.frombuffer(cloud.data, np.uint8).reshape(-1, cloud.point_stride)
    xyzi = np.stack(
        [
            raw[:, fields[n] : fields[n] + 4].copy().view("<f4")[:, 0]
            for n in ["x", "y", "z", "intensity"]
        ],
        axis=1,
    )
    np.testing.assert_array_equal(xyzi, seq.points(1))
    state = raw[:, fields["state"]]
    label = np.asarray(seq.labels("2.0")[1])
    i = np.floor((xyzi[:, 0] - GRID.x_min_m) / GRID.res_m).astype(int)
    j = np.floor((xyzi[:, 1] - GRID.y_min_m) / GRID.res_m).astype(int)
    inside = (i >= 0) & (i < GRID.height) & (j >= 0) & (j < GRID.width)
    assert 0 < inside.sum() < len(inside)
    np.testing.assert_array_equal(state[inside], label[i[inside], j[inside]])
    assert (state[~inside] == OUTSIDE_GRID).all()
    image = [m.message for m in messages if m.topic == "/radar/rd/B"][0]
    assert (image.encoding, image.width, image.height) == ("rgb8", 16, 24)
    pixels = np.frombuffer(image.data, np.uint8).reshape(image.height, image.width, 3)
    db = rd_magnitude_db(seq.cube(1))[1]
    expected = colormaps["magma"](np.clip((db + 60) / 60, 0, 1), bytes=True)[..., :3]
    np.testing.assert_array_equal(pixels[::-1], expected)  # nearest range gate at the bottom


def test_rig_transform_and_hfov(recording: tuple[Path, object]) -> None:
    messages, _, _ = read_mcap(recording[0])
    (tf,) = [m.message for m in messages if m.topic == "/tf"]
    (transform,) = tf.transforms
    assert (transform.parent_frame_id, transform.child_frame_id) == ("lidar", "radar")
    t = transform.translation
    assert (t.x, t.y, t.z) == pytest.approx((1.5, 0.4, -1.3))
    q = transform.rotation
    assert q.x**2 + q.y**2 + q.z**2 + q.w**2 == pytest.approx(1.0)
    (scene,) = [m.message for m in messages if m.topic == "/hfov"]
    points = scene.entities[0].lines[0].points
    assert (points[0].x, points[0].y) == pytest.approx((1.5, 0.4))
    far = np.hypot(points[1].x - 1.5, points[1].y - 0.4)
    assert far == pytest.approx(RIG.radar.max_range_m, rel=1e-5)


def test_beamformed_power(view_dataset: Path, recording: tuple[Path, object]) -> None:
    messages, _, metadata = read_mcap(recording[0])
    seq = open_dataset(view_dataset).sequence("seq-a")
    radar = RIG.radar
    azimuth = bf.azimuth_grid(radar)
    power = bf.range_azimuth_power(seq.cube(2), bf.steering_vectors(radar, azimuth), [0, 1])
    expected = bf.normalise_power(power, bf.leakage_gates(radar))
    bev = bf.sample_bev(expected, bf.bev_sampler(GRID, radar, azimuth, radar.n_range))
    grid = [m.message for m in messages if m.topic == "/radar/power_bev"][1]  # frame 2
    np.testing.assert_array_equal(grid_field(grid, "power").T, bev)
    image = [m.message for m in messages if m.topic == "/radar/range_azimuth"][1]
    assert (image.width, image.height) == (azimuth.size, radar.n_range)
    azimuths = [float(a) for a in metadata["rdbev"]["azimuth_deg"].split(",")]
    np.testing.assert_allclose(azimuths, np.degrees(azimuth), atol=1e-4)


def test_times_before_1970_are_refused(view_dataset: Path, tmp_path: Path) -> None:
    from rdbev_data.view import FoxgloveSink, ViewError, open_view_source

    sink = FoxgloveSink(tmp_path / "a.mcap", open_view_source(view_dataset, "seq-b").scene)
    with pytest.raises(ViewError, match="before 1970; MCAP times are unsigned"):
        sink._stamp(-5)
    sink.close()
