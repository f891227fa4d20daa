"""End to end on a real (tiny) dataset written with rdbev_data.store: baselines, eval, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli
from support.datasets import Frame, write_dataset

from rdbev_data.config import GridSpec, RadarConfig, RigConfig
from rdbev_data.errors import EvalError, LabelError
from rdbev_data.eval import evaluate, open_predictions, range_energy_frame, run_baseline
from rdbev_data.store import open_dataset

GRID = GridSpec(res_m=2.0)
RIG = RigConfig(radar=RadarConfig(n_rx=2, n_range=120, n_doppler=4, rx_positions_m=(0.0, 0.002)))
SOURCE = {"path": "fake.mcap", "format": "mcap", "size_bytes": 1, "sha256": "0" * 64}


def _states(rng: np.random.Generator) -> np.ndarray:
    states = rng.choice(np.array([1, 2, 3], np.uint8), size=GRID.shape, p=[0.25, 0.68, 0.07])
    states[:, :3] = 0
    return states


def _build(path: Path, seed: int, splits: dict[str, str], n_frames: int = 6) -> None:
    rng = np.random.default_rng(seed)

    def frame_of(_: int, __: str, i: int) -> Frame:
        t_ns = 1_000_000_000 + i * 100_000_000
        cube = rng.integers(-300, 300, size=RIG.radar.cube_shape, dtype=np.int16)
        return Frame(cube, t_ns, np.zeros((2, 4), np.float32), t_ns, sensor_time=i, frame_counter=i)

    sequences = {seq_id: (split, n_frames) for seq_id, split in splits.items()}
    write_dataset(
        path, RIG, sequences, frame_of, labels={GRID: lambda *_: _states(rng)}, sources=[SOURCE]
    )


@pytest.fixture(scope="module")
def dataset_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("store") / "drive.zarr"
    _build(path, 0, {"seq-a": "train", "seq-b": "train", "seq-c": "val", "seq-d": "val"})
    return path


def test_baselines_and_eval(dataset_path: Path, tmp_path: Path) -> None:
    ds = open_dataset(dataset_path)
    prior = run_baseline(dataset_path, 2.0, "random-prior", tmp_path / "prior.zarr")
    energy = run_baseline(ds, 2.0, "range-energy", tmp_path / "energy.zarr", split="all")
    r_prior = evaluate(dataset_path, prior, 2.0)
    val = np.concatenate([np.asarray(ds.sequence(s).labels("2.0")[:]) for s in ("seq-c", "seq-d")])
    val_pos_frac = np.sum(val == 3) / np.sum(val >= 2)
    assert r_prior.ap == pytest.approx(val_pos_frac, abs=1e-12)
    assert r_prior.pos_frac == pytest.approx(val_pos_frac, abs=1e-12)
    assert r_prior.frames == 12 and r_prior.dataset_id == ds.record["dataset_id"]
    preds = open_predictions(energy)
    assert preds.sequence_ids() == ["seq-a", "seq-b", "seq-c", "seq-d"]
    seq = ds.sequence("seq-c")
    expected = range_energy_frame(seq.cube(3), GRID, ds.rig.radar).astype(np.float16)
    np.testing.assert_array_equal(preds.probs("seq-c")[3], expected)
    r_energy = evaluate(ds, energy, "2.0")
    assert r_energy.cells == r_prior.cells and r_energy.ap is not None


def test_predictions_for_another_dataset(dataset_path: Path, tmp_path: Path) -> None:
    other = tmp_path / "other.zarr"
    _build(other, 1, {"seq-a": "train", "seq-c": "val"}, n_frames=2)
    prior = run_baseline(other, 2.0, "random-prior", tmp_path / "prior.zarr")
    with pytest.raises(EvalError, match="predictions were made for dataset"):
        evaluate(dataset_path, prior, 2.0)


def test_missing_labels_hint(dataset_path: Path, tmp_path: Path) -> None:
    energy = run_baseline(dataset_path, 0.5, "range-energy", tmp_path / "e05.zarr")
    assert open_predictions(energy).grid == GridSpec(res_m=0.5)
    with pytest.raises(LabelError, match=r"no labels at 0.5 m .*build them with `rdbev labels"):
        evaluate(dataset_path, energy, 0.5)


def test_cli_on_store(dataset_path: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    prior, energy = str(tmp_path / "prior.zarr"), str(tmp_path / "energy.zarr")
    for method, out in (("random-prior", prior), ("range-energy", energy)):
        result = runner.invoke(
            cli, ["baselines", str(dataset_path), "--res", "2.0", "--method", method, "-o", out]
        )
        assert result.exit_code == 0, result.output
    result = runner.invoke(cli, ["eval", str(dataset_path), prior, energy, "--res", "2.0"])
    assert result.exit_code == 0, result.output
    assert "Random prior" in result.stdout and "Range-energy projection" in result.stdout
    result = runner.invoke(cli, ["eval", str(dataset_path), energy, "--res", "2.0", "--json", "-"])
    assert json.loads(result.stdout)["bands"]["0-20m"]["cells"] > 0
    result = runner.invoke(cli, ["eval", str(dataset_path), energy, "--res", "0.5"])
    assert result.exit_code == 1 and "predictions are for resolution 2.0 m" in result.stderr
