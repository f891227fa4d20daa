"""evaluate(): agreement with a direct computation, and every refusal."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zarr
from sklearn.metrics import average_precision_score
from support.fakes import FakeDataset, fake_dataset

from rdbev_data.config import GridSpec
from rdbev_data.errors import EvalError, LabelError
from rdbev_data.eval import (
    EvalAccumulator,
    PredictionWriter,
    binning_for,
    evaluate,
    open_predictions,
)
from rdbev_data.eval.evaluation import parse_res, parse_split

PRODUCER = {"kind": "model", "name": "Ours"}


def _write(
    path: Path, ds: FakeDataset, grid: GridSpec, rng: np.random.Generator, dtype: str = "float16"
) -> dict[str, np.ndarray]:
    """Predictions correlated with the labels, for every sequence; returns them."""
    probs = {}
    with PredictionWriter(path, ds, grid, PRODUCER, dtype=dtype) as writer:
        for info in ds.sequences():
            states = ds.sequence(info.id).labels(grid.key)
            p = np.clip(rng.random(states.shape) * 0.7 + 0.3 * (states == 3), 0, 1).astype(dtype)
            writer.write_sequence(info.id, iter(p))
            probs[info.id] = p
    return probs


def _written(
    path: Path,
    rng: np.random.Generator,
    grid: GridSpec,
    splits: dict[str, str],
    n_frames: int,
    dtype: str = "float16",
) -> FakeDataset:
    """A fake dataset of ``splits`` (sequence id -> split) with predictions at ``path``."""
    ds = fake_dataset(rng, grid, splits, n_frames=n_frames)
    _write(path, ds, grid, rng, dtype)
    return ds


def _refused(ds: FakeDataset, store: Path, error: type[Exception], match: str) -> None:
    """evaluate() of ``store`` on ``ds`` at 2.0 m raises ``error`` matching ``match``."""
    with pytest.raises(error, match=match):
        evaluate(ds, store, 2.0)


@pytest.mark.parametrize("dtype", ["float16", "float32"])
def test_evaluate_matches_direct(tmp_path: Path, small_grid: GridSpec, dtype: str) -> None:
    rng = np.random.default_rng(0)
    ds = fake_dataset(rng, small_grid, {"t": "train", "v1": "val", "v2": "val"}, n_frames=70)
    probs = _write(tmp_path / "p.zarr", ds, small_grid, rng, dtype)
    frames = []
    r = evaluate(ds, tmp_path / "p.zarr", 2.0)
    direct = EvalAccumulator.for_grid(small_grid, ds.rig.radar, binning=binning_for(dtype))
    for seq_id in ("v1", "v2"):
        states = ds.sequence(seq_id).labels("2.0")
        direct.update(probs[seq_id], states)
        frames.append((probs[seq_id], states))
    ref = direct.result(
        method="Ours",
        producer=PRODUCER,
        dataset_id=ds.dataset_id,
        res="2.0",
        split="val",
        sequences=2,
    )
    assert r.to_dict(True) == ref.to_dict(True)
    assert (r.frames, r.sequences, r.method, r.split, r.res) == (140, 2, "Ours", "val", "2.0")
    p = np.concatenate([f[0] for f in frames])
    s = np.concatenate([f[1] for f in frames])
    m = s >= 2
    sk = average_precision_score(s[m] == 3, p[m].astype(np.float64))
    assert abs(r.ap - sk) <= max(r.ap_error_bound, 1e-12)  # type: ignore[operator]
    everything = evaluate(ds, open_predictions(tmp_path / "p.zarr"), "2.0", split="all")
    assert everything.frames == 210 and everything.sequences == 3
    progress: list[int] = []
    evaluate(ds, tmp_path / "p.zarr", 2.0, split="train", progress=progress.append)
    assert progress == [64, 70]


def test_mismatched_store(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(1)
    store = tmp_path / "p.zarr"
    ds = _written(store, rng, small_grid, {"v": "val"}, 2)
    with pytest.raises(EvalError, match=r"predictions are for resolution 2.0 m, not 0.5 m"):
        evaluate(ds, store, 0.5)
    other = fake_dataset(rng, small_grid, {"v": "val"}, n_frames=2)
    other.dataset_id = "another-id"
    _refused(
        other, store, EvalError, "made for dataset '0000.*but fake.zarr is dataset 'another-id'"
    )
    ds.sequence("v").attrs_by_res["2.0"]["grid"] = GridSpec(res_m=2.0, y_min_m=-40).to_dict()
    _refused(
        ds,
        store,
        EvalError,
        "y_min_m = -38.0, the labels grid -40; predictions were made for another grid",
    )


def test_missing_labels(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(2)
    store = tmp_path / "p.zarr"
    ds = fake_dataset(rng, small_grid, {"v": "val"}, n_frames=2)
    grid4 = GridSpec(res_m=4.0)
    with PredictionWriter(tmp_path / "p4.zarr", ds, grid4, PRODUCER) as w:
        w.write_sequence("v", [np.zeros(grid4.shape, np.float16)] * 2)
    with pytest.raises(
        LabelError, match=r"no labels at 4.0 m .*`rdbev labels fake.zarr --res 4.0`"
    ):
        evaluate(ds, tmp_path / "p4.zarr", 4.0)
    ds2 = _written(store, rng, small_grid, {"v": "val", "w": "val"}, 2)
    del ds2.sequence("w").labels_by_res["2.0"]
    _refused(ds2, store, LabelError, r"'w' has no labels at 2.0 m; build them with `rdbev labels")


def test_label_shape_mismatch(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(3)
    store = tmp_path / "p.zarr"
    ds = _written(store, rng, small_grid, {"v": "val"}, 2)
    ds.sequence("v").labels_by_res["2.0"] = np.zeros((2, 3, 3), np.uint8)
    _refused(ds, store, EvalError, r"'v': labels at 2.0 m have shape \(2, 3, 3\)")


def test_missing_sequence_and_frames(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(4)
    store = tmp_path / "p.zarr"
    ds = fake_dataset(rng, small_grid, {"v": "val", "w": "val"}, n_frames=3)
    with PredictionWriter(store, ds, small_grid, PRODUCER) as w:
        w.write_sequence("v", [np.zeros(small_grid.shape, np.float16)] * 3)
    _refused(ds, store, EvalError, r"no predictions for sequence 'w' \(frames 0..2\)")
    # A store whose sequence has fewer frames than the dataset (written by another tool).
    ds.sequence("v").n_frames = 5
    ds.sequence("v").labels_by_res["2.0"] = np.zeros((5, *small_grid.shape), np.uint8)
    _refused(
        ds, store, EvalError, r"'v' predictions have shape \(3, 30, 38\).*frames 3..4 are missing"
    )
    ds.sequence("v").n_frames = 2
    ds.sequence("v").labels_by_res["2.0"] = np.zeros((2, *small_grid.shape), np.uint8)
    _refused(ds, store, EvalError, "1 frames too many")


def test_bad_values_in_store(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(5)
    store = tmp_path / "p.zarr"
    ds = _written(store, rng, small_grid, {"v": "val"}, 70)
    arr = zarr.open_array(str(store / "sequences" / "v" / "prob"), mode="r+")
    arr[66, 7, 9] = np.nan
    _refused(ds, store, EvalError, r"sequence 'v' frame 66 cell \(row 7, col 9\): prediction nan")


def test_store_dtype_mismatch(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(7)
    store = tmp_path / "p.zarr"
    ds = _written(store, rng, small_grid, {"v": "val"}, 2, dtype="float32")
    root = zarr.open_group(str(store), mode="r+")
    record = dict(root.attrs["rdbev_predictions"])  # type: ignore[arg-type]
    root.attrs["rdbev_predictions"] = {**record, "dtype": "float16"}
    _refused(ds, store, EvalError, "'v' predictions are 'float32', the store record says 'float16'")


def test_bad_arguments(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(6)
    ds = _written(tmp_path / "p.zarr", rng, small_grid, {"v": "val"}, 1)
    with pytest.raises(EvalError, match="no sequences in split 'train'"):
        evaluate(ds, tmp_path / "p.zarr", 2.0, split="train")
    with pytest.raises(EvalError, match=r"split 'test' is not one of \('train', 'val', 'all'\)"):
        evaluate(ds, tmp_path / "p.zarr", 2.0, split="test")
    with pytest.raises(EvalError, match="resolution 'half' is not a number"):
        parse_res("half")
    with pytest.raises(EvalError, match=r"resolution -1.0 must be in \(0, 1000\)"):
        parse_res(-1.0)
    assert parse_res("0.50") == "0.5" and parse_split("all") is None
    with pytest.raises(EvalError, match="no predictions store here"):
        evaluate(ds, tmp_path / "none.zarr", 2.0)
