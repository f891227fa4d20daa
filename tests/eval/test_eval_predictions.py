"""The predictions store: round trips, temporary names, and every refusal."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import zarr
from support.fakes import fake_dataset

from rdbev_data.config import GridSpec
from rdbev_data.errors import EvalError
from rdbev_data.eval import (
    PREDICTIONS_FORMAT,
    PREDICTIONS_FORMAT_VERSION,
    PredictionWriter,
    method_name,
    open_predictions,
)

PRODUCER = {"kind": "baseline", "name": "test", "params": {"a": 1}}


def _frames(rng: np.random.Generator, n: int, grid: GridSpec, dtype: str = "float32"):  # type: ignore[no-untyped-def]
    return [rng.random(grid.shape).astype(dtype) for _ in range(n)]


@pytest.mark.parametrize("dtype", ["float16", "float32"])
def test_round_trip(tmp_path: Path, small_grid: GridSpec, dtype: str) -> None:
    rng = np.random.default_rng(0)
    ds = fake_dataset(rng, small_grid, {"a": "val", "b": "val"}, n_frames=70)
    frames = {s: _frames(rng, 70, small_grid) for s in ("a", "b")}
    out = tmp_path / "p.zarr"
    with PredictionWriter(out, ds, small_grid, PRODUCER, dtype=dtype) as writer:
        for seq_id, probs in frames.items():
            assert writer.write_sequence(seq_id, iter(probs)) == 70
        assert writer.written == ["a", "b"]
    preds = open_predictions(out)
    assert preds.sequence_ids() == ["a", "b"]
    assert preds.grid == small_grid and preds.res == "2.0" and preds.dtype == dtype
    assert preds.producer == PRODUCER and preds.dataset_id == ds.dataset_id
    assert preds.split == "val" and preds.complete
    rec = preds.record
    assert (
        rec["format"] == PREDICTIONS_FORMAT and rec["format_version"] == PREDICTIONS_FORMAT_VERSION
    )
    assert rec["grid"] == small_grid.to_dict() and rec["sequences"] == 2
    assert rec["toolkit_version"]
    arr = preds.probs("a")
    assert arr.shape == (70, *small_grid.shape) and arr.dtype == np.dtype(dtype)
    assert arr.chunks == (1, *small_grid.shape)
    assert arr.metadata.dimension_names == ("frame", "x", "y")
    np.testing.assert_array_equal(arr[:], np.stack(frames["a"]).astype(dtype))
    assert zarr.open_group(str(out / "sequences" / "a"), mode="r").attrs["complete"] is True


def test_split_inferred_mixed_or_given(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(1)
    ds = fake_dataset(rng, small_grid, {"a": "train", "b": "val"}, n_frames=2)
    with PredictionWriter(tmp_path / "m.zarr", ds, small_grid, PRODUCER) as w:
        for s in ("a", "b"):
            w.write_sequence(s, _frames(rng, 2, small_grid, "float16"))
    assert open_predictions(tmp_path / "m.zarr").split == "mixed"
    with PredictionWriter(tmp_path / "g.zarr", ds, small_grid, PRODUCER, split="all") as w:
        w.write_sequence("a", _frames(rng, 2, small_grid, "float16"))
    assert open_predictions(tmp_path / "g.zarr").split == "all"


def test_failed_sequence_leaves_nothing_visible(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(2)
    ds = fake_dataset(rng, small_grid, {"a": "val"}, n_frames=100)
    out = tmp_path / "p.zarr"

    def interrupted():  # type: ignore[no-untyped-def]
        yield from _frames(rng, 70, small_grid)
        raise KeyboardInterrupt

    writer = PredictionWriter(out, ds, small_grid, PRODUCER)
    with pytest.raises(KeyboardInterrupt):
        writer.write_sequence("a", interrupted())
    assert sorted(p.name for p in (out / "sequences").iterdir()) == ["zarr.json"]
    preds = open_predictions(out)
    assert preds.sequence_ids() == [] and not preds.complete
    writer.write_sequence("a", _frames(rng, 100, small_grid))
    writer.close()
    writer.close()
    assert open_predictions(out).sequence_ids() == ["a"]
    with pytest.raises(EvalError, match="writer is closed"):
        writer.write_sequence("a", [])


def test_frame_errors(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(3)
    ds = fake_dataset(rng, small_grid, {"a": "val"}, n_frames=3)
    w = PredictionWriter(tmp_path / "p.zarr", ds, small_grid, PRODUCER)
    good = _frames(rng, 3, small_grid)
    with pytest.raises(EvalError, match=r"'a': 2 prediction frames given, the dataset has 3"):
        w.write_sequence("a", good[:2])
    with pytest.raises(EvalError, match="'a': more than its 3 frames"):
        w.write_sequence("a", good + good[:1])
    with pytest.raises(EvalError, match=r"'a' frame 1: prediction shape \(2, 2\) != grid shape"):
        w.write_sequence("a", [good[0], np.zeros((2, 2), np.float32)])
    bad = good[2].copy()
    bad[4, 5] = np.nan
    with pytest.raises(EvalError, match=r"'a' frame 2 cell \(row 4, col 5\): prediction nan"):
        w.write_sequence("a", [good[0], good[1], bad])
    bad[4, 5] = 1.25
    with pytest.raises(EvalError, match=r"prediction 1.25 is not a probability"):
        w.write_sequence("a", [good[0], good[1], bad])
    with pytest.raises(EvalError, match="must be float, got 'int64'"):
        w.write_sequence("a", [np.zeros(small_grid.shape, np.int64)] * 3)
    with pytest.raises(EvalError, match="sequence 'zz' is not in the dataset"):
        w.write_sequence("zz", good)
    assert open_predictions(tmp_path / "p.zarr").sequence_ids() == []
    w.write_sequence("a", good)
    with pytest.raises(EvalError, match="'a' was already written"):
        w.write_sequence("a", good)


def test_writer_refusals(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(4)
    ds = fake_dataset(rng, small_grid, {"a": "val"}, n_frames=1)
    with pytest.raises(EvalError, match="only be written to a local path"):
        PredictionWriter("s3://bucket/p.zarr", ds, small_grid, PRODUCER)
    with pytest.raises(EvalError, match="dtype 'float64' is not supported"):
        PredictionWriter(tmp_path / "x.zarr", ds, small_grid, PRODUCER, dtype="float64")
    with pytest.raises(EvalError, match="must be a dict with a 'kind' entry"):
        PredictionWriter(tmp_path / "x.zarr", ds, small_grid, {"name": "x"})
    with pytest.raises(EvalError, match="not JSON-serialisable"):
        PredictionWriter(tmp_path / "x.zarr", ds, small_grid, {"kind": "x", "v": object()})
    out = tmp_path / "p.zarr"
    with PredictionWriter(out, ds, small_grid, PRODUCER) as w:
        w.write_sequence("a", _frames(rng, 1, small_grid))
    with pytest.raises(EvalError, match="exists; pass overwrite=True"):
        PredictionWriter(out, ds, small_grid, PRODUCER)
    with PredictionWriter(out, ds, small_grid, {"kind": "model"}, overwrite=True):
        pass
    assert open_predictions(out).producer == {"kind": "model"}
    other = tmp_path / "other"
    other.mkdir()
    (other / "precious.txt").write_text("keep me")
    with pytest.raises(EvalError, match="not a predictions store; refusing to replace"):
        PredictionWriter(other, ds, small_grid, PRODUCER, overwrite=True)
    assert (other / "precious.txt").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    PredictionWriter(empty, ds, small_grid, PRODUCER, overwrite=True).close()
    assert open_predictions(empty).complete


def test_open_refusals(tmp_path: Path, small_grid: GridSpec) -> None:
    with pytest.raises(EvalError, match="no predictions store here"):
        open_predictions(tmp_path / "missing.zarr")
    zarr.open_group(str(tmp_path / "plain.zarr"), mode="w")
    with pytest.raises(EvalError, match="not an rdbev predictions store"):
        open_predictions(tmp_path / "plain.zarr")
    rng = np.random.default_rng(5)
    ds = fake_dataset(rng, small_grid, {"a": "val"}, n_frames=1)
    out = tmp_path / "p.zarr"
    PredictionWriter(out, ds, small_grid, PRODUCER).close()
    root = zarr.open_group(str(out), mode="r+")
    record = dict(root.attrs["rdbev_predictions"])  # type: ignore[arg-type]
    root.attrs["rdbev_predictions"] = {**record, "format_version": "2.0"}
    with pytest.raises(EvalError, match="version '2.0' is not supported"):
        open_predictions(out)
    root.attrs["rdbev_predictions"] = {**record, "grid": {"res_m": "x"}}
    with pytest.raises(EvalError, match="no valid grid"):
        open_predictions(out)
    root.attrs["rdbev_predictions"] = {**record, "dtype": "int8"}
    with pytest.raises(EvalError, match="dtype 'int8'"):
        _ = open_predictions(out).dtype
    root.attrs["rdbev_predictions"] = record
    with pytest.raises(EvalError, match="no predictions for sequence 'a'"):
        open_predictions(out).probs("a")
    json.dumps(open_predictions(out).record)


def test_method_name() -> None:
    assert method_name({"kind": "baseline", "name": "random-prior"}) == "Random prior"
    assert method_name({"kind": "baseline", "name": "range-energy"}) == "Range-energy projection"
    assert method_name({"kind": "model", "name": "Ours"}) == "Ours"
    assert (
        method_name({"kind": "model", "checkpoint_sha256": "abcdef0123456789"}) == "Model abcdef01"
    )
    assert method_name({"kind": "model"}) == "model"
