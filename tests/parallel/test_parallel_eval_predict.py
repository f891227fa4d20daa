"""baselines and predict on local processes and a real Dask cluster equal a serial run;
per-sequence writes of the predictions store survive retried tasks."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zarr
from click.testing import CliRunner
from rdbev_cli.main import cli
from support.cli import one_error_line
from support.model import make_dataset

from rdbev_data.config import GridSpec
from rdbev_data.errors import EvalError
from rdbev_data.eval import (
    PredictionWriter,
    open_predictions,
    run_baseline,
    write_sequence_group,
)
from rdbev_data.store import open_dataset

SEQUENCES = {"t1": ("train", 5), "t2": ("train", 3), "v1": ("val", 4), "v2": ("val", 3)}
# A coarse grid (30 x 38 cells): how a stage is spread over processes does not depend on
# the cell size, and the beamform baseline and the model cost a sixteenth of 0.5 m's.
RES = 2.0


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(
        tmp_path_factory.mktemp("data") / "ds.zarr", sequences=SEQUENCES, resolutions=(RES,)
    )


@pytest.fixture(scope="module")
def run_dir(dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("torch")
    from rdbev_data.model import train

    run = tmp_path_factory.mktemp("run")
    train(dataset, run, res_m=RES, preset="tiny", epochs=1, device="cpu", progress=False)
    return run


def _content(path: Path) -> dict[str, Any]:
    """Everything a predictions store holds: record, names under sequences/, and per
    sequence its group attributes and probabilities."""
    preds = open_predictions(path)
    root = zarr.open_group(str(path), mode="r")
    out: dict[str, Any] = {
        "record": preds.record,
        "names": sorted(p.name for p in (path / "sequences").iterdir()),
    }
    for seq_id in preds.sequence_ids():
        out[f"{seq_id}/attrs"] = dict(root[f"sequences/{seq_id}"].attrs)
        out[f"{seq_id}/prob"] = preds.probs(seq_id)[:]
    return out


def _assert_same(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for key, value in a.items():
        if key.endswith("/prob"):
            assert value.dtype == b[key].dtype, key
            np.testing.assert_array_equal(value, b[key], err_msg=key)
        else:
            assert value == b[key], key


@pytest.mark.timeout(300)
@pytest.mark.parametrize("method", ["random-prior", "range-energy", "beamform"])
def test_baselines_on_processes_and_dask_equal_serial(
    dataset: Path, tmp_path: Path, dask_cluster: Any, method: str, monkeypatch: Any
) -> None:
    serial = run_baseline(dataset, RES, method, tmp_path / "serial.zarr", split="all")
    frames: list[int] = []
    local = run_baseline(
        dataset, RES, method, tmp_path / "p.zarr", split="all", workers=2, progress=frames.append
    )
    assert frames == [5, 8, 12, 15]  # after each sequence, in dataset order
    monkeypatch.chdir(tmp_path)  # paths relative to a folder the Dask workers do not share
    rel_dataset = os.path.relpath(dataset, tmp_path)
    run_baseline(rel_dataset, RES, method, "d.zarr", split="all", scheduler=dask_cluster.address)
    dask = tmp_path / "d.zarr"
    expected = _content(serial)
    assert expected["names"] == ["t1", "t2", "v1", "v2", "zarr.json"]
    assert expected["record"]["complete"] and expected["record"]["sequences"] == 4
    _assert_same(expected, _content(local))
    _assert_same(expected, _content(dask))


def test_baselines_cli_workers(dataset: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "energy.zarr"
    args = ["baselines", str(dataset), "--method", "range-energy", "--split", "all", "--res", "2"]
    result = runner.invoke(cli, [*args, "-o", str(out), "--workers", "2"])
    assert result.exit_code == 0, result.output
    assert "4 sequences, 15 frames" in result.stdout
    serial = run_baseline(dataset, RES, "range-energy", tmp_path / "serial.zarr", split="all")
    _assert_same(_content(serial), _content(out))
    line = one_error_line(runner.invoke(cli, [*args, "-o", str(out), "--workers", "0"]))
    assert "--workers 0 must be an integer >= 1" in line


@pytest.mark.parametrize(
    ("scheduler", "message"),
    [
        ("tcp://127.0.0.1:1", "cannot reach the Dask scheduler at 'tcp://127.0.0.1:1'"),
        ("nonsense://x", "is not a Dask scheduler address"),
    ],
)
def test_bad_scheduler_one_error_line(
    dataset: Path, run_dir: Path, tmp_path: Path, scheduler: str, message: str
) -> None:
    runner = CliRunner()
    out = tmp_path / "p.zarr"
    for args in (
        ["baselines", str(dataset), "--method", "random-prior", "--res", "2", "-o", str(out)],
        ["predict", str(run_dir), str(dataset), "--device", "cpu", "--no-progress", "-o", str(out)],
    ):
        line = one_error_line(runner.invoke(cli, [*args, "--scheduler", scheduler]))
        assert message in line
        assert not out.exists()  # checked before the store is made


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_predict_on_processes_and_dask_equal_serial(
    dataset: Path, run_dir: Path, tmp_path: Path, dask_cluster: Any, monkeypatch: Any
) -> None:
    from rdbev_data.model import predict

    common: dict[str, Any] = {"device": "cpu", "batch_size": 2, "progress": False}
    serial = predict(run_dir, dataset, None, out=tmp_path / "serial.zarr", **common)
    local = predict(run_dir, dataset, None, out=tmp_path / "p.zarr", workers=2, **common)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", dask_cluster.address)
    monkeypatch.chdir(tmp_path)  # paths relative to a folder the Dask workers do not share
    relative = [os.path.relpath(p, tmp_path) for p in (run_dir, dataset)]
    predict(*relative, None, out="d.zarr", **common)
    dask = tmp_path / "d.zarr"
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS")
    expected = _content(serial)
    assert expected["names"] == ["t1", "t2", "v1", "v2", "zarr.json"]
    assert expected["record"]["producer"]["kind"] == "model"
    _assert_same(expected, _content(local))
    _assert_same(expected, _content(dask))


def test_predict_cli_options(dataset: Path, run_dir: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "p.zarr"
    base = ["predict", str(run_dir), str(dataset), "--device", "cpu", "--no-progress"]
    result = runner.invoke(cli, [*base, "--loader-workers", "0", "--workers", "1", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert open_predictions(out).sequence_ids() == ["v1", "v2"]
    line = one_error_line(runner.invoke(cli, [*base, "--storage-option", "anon", "-o", "x.zarr"]))
    assert "storage option 'anon' is not KEY=VALUE" in line
    line = one_error_line(
        runner.invoke(cli, [*base, "--storage-option", "anon=true", "-o", str(tmp_path / "q")])
    )
    assert "apply to URLs only" in line


def test_retried_task_never_duplicates(dataset: Path, tmp_path: Path) -> None:
    ds = open_dataset(dataset)
    grid = GridSpec(res_m=2.0)
    frames = [np.full(grid.shape, 0.25, np.float16)] * 4
    out = tmp_path / "p.zarr"
    writer = PredictionWriter(out, ds, grid, {"kind": "test"}, split="val")
    target = writer.target("v1")
    with pytest.raises(EvalError, match="did not finish"):
        writer.mark_written("v1")
    # An attempt whose worker died mid-sequence left a half-written temporary group.
    half = out / "sequences" / ".tmp-v1-deadbeef0000"
    half.mkdir()
    (half / "zarr.json").write_text('{"zarr_format": 3, "node_type": "group", "attributes": {}}')
    assert write_sequence_group(target, iter(frames)) == 4
    done = out / "sequences" / "v1" / "prob" / "zarr.json"
    mtime = done.stat().st_mtime_ns
    # A retry of a task whose first attempt finished keeps that group as it is.
    assert write_sequence_group(target, iter(frames)) == 4
    assert done.stat().st_mtime_ns == mtime
    writer.mark_written("v1")
    with pytest.raises(EvalError, match="'v1' was already written"):
        writer.mark_written("v1")
    writer.close()
    assert sorted(p.name for p in (out / "sequences").iterdir()) == ["v1", "zarr.json"]
    preds = open_predictions(out)
    assert preds.sequence_ids() == ["v1"] and preds.record["sequences"] == 1
    np.testing.assert_array_equal(preds.probs("v1")[:], np.stack(frames))
