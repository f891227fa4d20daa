"""`rdbev viz`: the paper's panels render headless with the label colours."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli
from support.datasets import Frame, write_dataset

from rdbev_data.config import GridSpec, RadarConfig, RigConfig
from rdbev_data.eval import run_baseline
from rdbev_data.store import open_dataset
from rdbev_data.viz import STATE_COLOURS, draw_frame, parse_frame_ref, rd_magnitude_db, state_rgb

pytest.importorskip("matplotlib")

GRID = GridSpec(res_m=2.0)
RIG = RigConfig(radar=RadarConfig(n_rx=2, n_range=40, n_doppler=16, rx_positions_m=(0.0, 0.002)))
SOURCE = {"path": "fake.mcap", "format": "mcap", "size_bytes": 1, "sha256": "0" * 64}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("viz") / "drive.zarr"
    rng = np.random.default_rng(0)

    def frame_of(_: int, __: str, i: int) -> Frame:
        cube = rng.integers(-300, 300, size=RIG.radar.cube_shape, dtype=np.int16)
        pts = rng.uniform(-20, 40, size=(50, 4)).astype(np.float32)
        return Frame(cube, 10**9 + i, pts, 10**9 + i, sensor_time=i, frame_counter=i)

    return write_dataset(
        path,
        RIG,
        {"seq-a": ("val", 3)},
        frame_of,
        labels={GRID: lambda *_: rng.integers(0, 4, size=GRID.shape).astype(np.uint8)},
        sources=[SOURCE],
    )


def test_state_colours_are_the_papers() -> None:
    state = np.array([[0, 1], [2, 3]], np.uint8)
    rgb = state_rgb(state)
    assert rgb.shape == (2, 2, 3)
    np.testing.assert_array_equal(rgb[1, 1], STATE_COLOURS[3])
    assert tuple(STATE_COLOURS[0]) == (0, 0, 0)  # outside HFOV black


def test_rd_magnitude_centres_zero_doppler() -> None:
    cube = np.zeros((2, 1, 4, 8, 2), np.int16)
    cube[0, 0, 2, 0, 0] = 1000  # zero Doppler is bin 0 on the wire
    db = rd_magnitude_db(cube)
    assert db.shape == (4, 8)
    assert np.unravel_index(np.argmax(db), db.shape) == (2, 4)
    assert db.max() == 0.0


def test_frame_figure_has_size_and_label_colours(dataset: Path, tmp_path: Path) -> None:
    ds = open_dataset(dataset)
    preds = run_baseline(dataset, 2.0, "range-energy", tmp_path / "p.zarr")
    out = tmp_path / "fig.png"
    info = draw_frame(
        ds, parse_frame_ref("seq-a:1"), out, res=2.0, preds=preds, baseline=True, points=True
    )
    assert info["panels"] == ["rd", "gt", "pred", "range-energy", "points"]
    import matplotlib.image as mpimg

    png = mpimg.imread(out)
    assert png.shape[1] == info["size_px"][0] and png.shape[0] == info["size_px"][1]
    assert info["size_px"] == [int(3.6 * 5 * 100), 420]
    state = np.asarray(ds.sequence("seq-a").labels("2.0")[1])
    assert info["state_counts"] == np.bincount(state.ravel(), minlength=4).tolist()
    rgb = state_rgb(state).reshape(-1, 3)
    for s in range(4):
        assert (rgb == STATE_COLOURS[s]).all(axis=1).sum() == info["state_counts"][s]
    # each label colour appears in the rendered picture
    pixels = (png[..., :3] * 255).round().astype(np.uint8).reshape(-1, 3)
    for colour in STATE_COLOURS:
        assert (np.abs(pixels.astype(int) - colour.astype(int)).sum(axis=1) <= 3).any()


def test_cli_viz_and_chirps(dataset: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "f.png"
    result = runner.invoke(
        cli,
        ["viz", str(dataset), "--frame", "seq-a:0", "--res", "2", "-o", str(out), "--json", "-"],
    )
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["panels"] == ["rd", "gt"]
    assert out.stat().st_size > 1000
    result = runner.invoke(
        cli, ["viz", str(dataset), "--frame", "seq-a:0", "--res", "2", "--chirps", "-o", str(out)]
    )
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize(
    ("frame", "match"),
    [
        ("seq-a", "must look like SEQUENCE_ID:INDEX"),
        ("nope:0", "sequence 'nope' not in the dataset"),
        ("seq-a:9", "frame 9 out of range"),
    ],
)
def test_cli_viz_bad_frame(dataset: Path, tmp_path: Path, frame: str, match: str) -> None:
    result = CliRunner().invoke(
        cli, ["viz", str(dataset), "--frame", frame, "--res", "2", "-o", str(tmp_path / "x.png")]
    )
    assert result.exit_code == 1
    assert match in result.output
