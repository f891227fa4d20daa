"""Baselines: random prior and range-energy projection."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support.fakes import fake_dataset

from rdbev_data.config import GridSpec, RadarConfig
from rdbev_data.errors import EvalError, LabelError
from rdbev_data.eval import evaluate, open_predictions, range_energy_frame, run_baseline
from rdbev_data.eval.bands import cell_polar
from rdbev_data.eval.baselines import (
    label_grid,
    normalise_profile,
    range_gate_map,
    range_profile,
    train_pos_frac,
)


def test_random_prior_ap_is_val_pos_frac(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(0)
    ds = fake_dataset(rng, small_grid, {"t1": "train", "t2": "train", "v": "val"}, n_frames=8)
    out = run_baseline(ds, 2.0, "random-prior", tmp_path / "prior.zarr")
    preds = open_predictions(out)
    assert preds.sequence_ids() == ["v"]
    train = np.concatenate([ds.sequence(s).labels("2.0") for s in ("t1", "t2")])
    pos_frac = np.sum(train == 3) / np.sum(train >= 2)
    params = preds.producer["params"]
    assert params["pos_frac_train"] == pytest.approx(pos_frac)
    assert params["train_frames"] == 16 and params["train_cells"] == int(np.sum(train >= 2))
    assert np.all(preds.probs("v")[:] == np.float16(pos_frac))
    r = evaluate(ds, out, 2.0)
    val = ds.sequence("v").labels("2.0")
    assert r.ap == pytest.approx(np.sum(val == 3) / np.sum(val >= 2), abs=1e-12)
    assert r.ap == pytest.approx(r.pos_frac, abs=1e-12)
    assert r.constant_scores and r.uhr == 1.0 and r.method == "Random prior"
    assert preds.producer["name"] == "random-prior" and preds.split == "val"


def test_range_profile_and_projection() -> None:
    rng = np.random.default_rng(1)
    cube = rng.integers(-50, 50, size=(2, 3, 10, 4, 2), dtype=np.int16)
    expected = np.zeros(10)
    for r in range(10):
        expected[r] = np.mean(
            [
                np.hypot(*cube[c, a, r, d].astype(float))
                for c in range(2)
                for a in range(3)
                for d in range(4)
            ]
        )
    np.testing.assert_allclose(range_profile(cube), expected, rtol=1e-6)
    np.testing.assert_allclose(range_profile(np.stack([cube, cube]))[1], expected, rtol=1e-6)
    norm = normalise_profile(np.array([[2.0, 4.0, 3.0], [5.0, 5.0, 5.0]], np.float32))
    np.testing.assert_allclose(norm, [[0.0, 1.0, 0.5], [0.0, 0.0, 0.0]])
    with pytest.raises(EvalError, match=r"cube shape \(3, 4\) is not"):
        range_profile(np.zeros((3, 4), np.int16))


def test_range_energy_frame_maps_gates_to_cells() -> None:
    grid = GridSpec(res_m=1.0)
    radar = RadarConfig(range_gate_m=0.5)
    cube = np.zeros((1, 1, 60, 2, 2), np.int16)
    cube[0, 0, 41, :, 0] = 100  # gate 41: 20.5-21.0 m from the radar
    frame = range_energy_frame(cube, grid, radar)
    range_m, _ = cell_polar(grid, radar)
    lit = np.floor(range_m / 0.5) == 41
    assert frame.dtype == np.float32 and frame.shape == grid.shape
    assert lit.any() and np.all(frame[lit] == 1.0) and np.all(frame[~lit] == 0.0)
    gates = range_gate_map(grid, radar, 60)
    assert gates.max() == 59 and np.all(gates[range_m >= 30.0] == -1)


def test_range_energy_run(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(2)
    ds = fake_dataset(rng, small_grid, {"t": "train", "v": "val"}, n_frames=20, cubes=True)
    out = run_baseline(ds, "2.0", "range-energy", tmp_path / "e.zarr", split="all")
    preds = open_predictions(out)
    assert preds.sequence_ids() == ["t", "v"] and preds.split == "all"
    seq = ds.sequence("v")
    for i in (0, 19):
        expected = range_energy_frame(seq.cube(i), small_grid, ds.rig.radar).astype(np.float16)
        np.testing.assert_array_equal(preds.probs("v")[i], expected)
    r = evaluate(ds, out, 2.0)
    assert r.method == "Range-energy projection" and r.frames == 20
    with pytest.raises(EvalError, match="exists; pass overwrite=True"):
        run_baseline(ds, 2.0, "range-energy", out)
    progress: list[int] = []
    run_baseline(ds, 2.0, "range-energy", out, overwrite=True, progress=progress.append)
    assert progress == [20]


def test_baseline_refusals(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(3)
    ds = fake_dataset(rng, small_grid, {"v": "val"}, n_frames=2)
    with pytest.raises(EvalError, match="baseline 'oracle' is not one of"):
        run_baseline(ds, 2.0, "oracle", tmp_path / "x.zarr")
    with pytest.raises(EvalError, match="no train sequences; the random prior"):
        run_baseline(ds, 2.0, "random-prior", tmp_path / "x.zarr")
    with pytest.raises(EvalError, match="no sequences in split 'train'"):
        run_baseline(ds, 2.0, "range-energy", tmp_path / "x.zarr", split="train")
    ds2 = fake_dataset(rng, small_grid, {"t": "train", "v": "val"}, n_frames=2)
    del ds2.sequence("t").labels_by_res["2.0"]
    with pytest.raises(
        LabelError, match="'t' has no labels at 2.0 m; build them with `rdbev labels"
    ):
        train_pos_frac(ds2, "2.0")
    ds3 = fake_dataset(rng, small_grid, {"t": "train"}, n_frames=2)
    ds3.sequence("t").labels_by_res["2.0"][:] = 1
    with pytest.raises(EvalError, match="hold no M_sup cell"):
        train_pos_frac(ds3, "2.0")


def test_label_grid_from_attrs_or_default(small_grid: GridSpec) -> None:
    rng = np.random.default_rng(4)
    ds = fake_dataset(rng, small_grid, {"v": "val"}, n_frames=1)
    custom = GridSpec(res_m=2.0, x_max_m=40.0)
    ds.sequence("v").attrs_by_res["2.0"]["grid"] = custom.to_dict()
    assert label_grid(ds, "2.0") == custom
    assert label_grid(ds, "0.5") == GridSpec(res_m=0.5)
