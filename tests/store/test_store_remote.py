"""Reading a dataset over HTTP: the results must equal the local ones."""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli
from support.http_servers import KINDS, Server
from support.store import flip_byte_in_chunk, frame

from rdbev_data.errors import DatasetNotFoundError, EvalError
from rdbev_data.eval import open_predictions, run_baseline
from rdbev_data.store import DatasetCorruptError, dataset_summary, open_dataset, validate_dataset


@pytest.fixture(scope="module", params=KINDS)
def served(
    request: pytest.FixtureRequest, good_dataset: Path, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[Server, Path]]:
    """(server, served folder) with good.zarr, a corrupt copy bad.zarr and the
    range-energy predictions preds.zarr for good.zarr in it; shared by the tests of one
    server kind, which leave those as they are (new files get names of their own)."""
    work = tmp_path_factory.mktemp("served")
    folder = work / "www"
    folder.mkdir()
    shutil.copytree(good_dataset, folder / "good.zarr")
    run_baseline(folder / "good.zarr", 5.0, "range-energy", folder / "preds.zarr", split="all")
    shutil.copytree(good_dataset, folder / "bad.zarr")
    flip_byte_in_chunk(folder / "bad.zarr/sequences/drive-0000/radar/cube/c/0/0/0/0/0/0", 5, 16)
    server = Server(request.param, folder, work / "server")
    try:
        yield server, folder
    finally:
        server.stop()


def without_location(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "location"}


@pytest.mark.timeout(120)
def test_remote_read_equals_local(served: tuple[Server, Path]) -> None:
    server, folder = served
    url = server.url("good.zarr")
    before = server.requests()
    ds = open_dataset(url)
    ds.index()
    assert server.requests() - before == 3  # range probe, zarr.json (consolidated), index
    local = open_dataset(folder / "good.zarr")
    assert without_location(dataset_summary(ds)) == without_location(dataset_summary(local))
    assert ds.index().equals(local.index())
    reader = ds.sequence("drive-0000")
    np.testing.assert_array_equal(reader.cube(17), frame(0, 17)["cube"])
    np.testing.assert_array_equal(reader.points(3), frame(0, 3)["points"])
    assert reader._points_source is None  # remote points are read through zarr-python
    np.testing.assert_array_equal(
        np.asarray(reader.labels("5.0")), np.asarray(local.sequence("drive-0000").labels("5.0"))
    )
    assert validate_dataset(url) == validate_dataset(folder / "good.zarr") == []
    bad_remote = validate_dataset(server.url("bad.zarr"))
    assert bad_remote == validate_dataset(folder / "bad.zarr") and len(bad_remote) == 1
    with pytest.raises(DatasetCorruptError, match="radar/cube frame 5 is corrupt"):
        open_dataset(server.url("bad.zarr")).sequence("drive-0000").cube(5)


@pytest.mark.timeout(120)
def test_remote_cli_and_missing_url(served: tuple[Server, Path]) -> None:
    server, folder = served
    runner = CliRunner()
    remote = runner.invoke(cli, ["info", server.url("good.zarr"), "--json", "-"])
    local = runner.invoke(cli, ["info", str(folder / "good.zarr"), "--json", "-"])
    assert remote.exit_code == 0 and local.exit_code == 0
    assert remote.output.replace(server.url("good.zarr"), "X") == local.output.replace(
        str(folder / "good.zarr"), "X"
    )
    result = runner.invoke(cli, ["validate", server.url("bad.zarr")])
    assert (
        result.exit_code == 1
        and "radar/cube: frame 5 (chunk 5): crc32c checksum mismatch" in result.output
    )
    with pytest.raises(
        DatasetNotFoundError, match="no dataset at 'http://127.0.0.1:.*/nothing.zarr'"
    ):
        open_dataset(server.url("nothing.zarr"))
    result = runner.invoke(cli, ["info", server.url("nothing.zarr")])
    assert result.exit_code == 1 and "error: no dataset at" in result.output


def eval_json(*args: str) -> dict:
    result = CliRunner().invoke(
        cli, ["eval", *args, "--res", "5.0", "--split", "all", "--json", "-"]
    )
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


@pytest.mark.timeout(120)
def test_remote_eval_equals_local(served: tuple[Server, Path]) -> None:
    server, folder = served
    local = eval_json(str(folder / "good.zarr"), str(folder / "preds.zarr"))
    assert local["frames"] == 25
    assert eval_json(server.url("good.zarr"), str(folder / "preds.zarr")) == local


def strip_consolidated(store: Path) -> None:
    """Make ``store`` look written before predictions stores were consolidated."""
    meta = json.loads((store / "zarr.json").read_text())
    del meta["consolidated_metadata"]
    (store / "zarr.json").write_text(json.dumps(meta))


@pytest.mark.timeout(120)
def test_remote_predictions_over_http(served: tuple[Server, Path]) -> None:
    server, folder = served
    local = eval_json(str(folder / "good.zarr"), str(folder / "preds.zarr"))
    before = server.requests()
    preds = open_predictions(server.url("preds.zarr"))
    assert preds.sequence_ids() == ["drive-0000", "drive-0001"]
    assert server.requests() - before == 2  # range probe, zarr.json (consolidated)
    assert eval_json(server.url("good.zarr"), server.url("preds.zarr")) == local


@pytest.mark.timeout(120)
def test_remote_predictions_corrupt_or_not_consolidated(served: tuple[Server, Path]) -> None:
    server, folder = served
    shutil.copytree(folder / "preds.zarr", folder / "bad_preds.zarr")
    flip_byte_in_chunk(folder / "bad_preds.zarr/sequences/drive-0000/prob/c/0/0/0", 5, 64)
    for location in (server.url("bad_preds.zarr"), str(folder / "bad_preds.zarr")):
        result = CliRunner().invoke(
            cli, ["eval", server.url("good.zarr"), location, "--res", "5.0", "--split", "all"]
        )
        assert result.exit_code == 1 and result.output.count("\n") == 1, result.output
        assert "sequences/drive-0000/prob frame 5 is corrupt: crc32c checksum mismatch" in (
            result.output
        )
    shutil.copytree(folder / "preds.zarr", folder / "old_preds.zarr")
    strip_consolidated(folder / "old_preds.zarr")
    assert open_predictions(folder / "old_preds.zarr").sequence_ids() == [
        "drive-0000",
        "drive-0001",
    ]
    with pytest.raises(EvalError, match=r"no consolidated metadata .*store\.consolidate\(\)"):
        open_predictions(server.url("old_preds.zarr"))
    with pytest.raises(EvalError, match="nothing.zarr: no predictions store here"):
        open_predictions(server.url("nothing.zarr"))


def _train(location: str, run: Path) -> dict:
    """History and weights of `rdbev train LOCATION`, on one torch thread as in
    tests/model (busy-waiting OpenMP threads crawl on a shared 2-core machine)."""
    torch = pytest.importorskip("torch")
    args = ["train", location, "--res", "5", "--preset", "tiny", "--epochs", "1"]
    args += ["--device", "cpu", "--no-progress", "--lr", "3e-3", "-o", str(run)]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        result = CliRunner().invoke(cli, args)
    finally:
        torch.set_num_threads(threads)
    assert result.exit_code == 0, result.output
    history = json.loads((run / "history.json").read_text())
    history["weights"] = torch.load(run / "checkpoint.pt", weights_only=True)["model_state"]
    return history


@pytest.fixture(scope="module")
def local_training(good_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """`rdbev train` on good.zarr read from disk: the run each server's must equal."""
    return _train(str(good_dataset), tmp_path_factory.mktemp("local-train") / "run")


@pytest.mark.timeout(300)
def test_remote_train_equals_local(
    served: tuple[Server, Path], local_training: dict, tmp_path: Path
) -> None:
    """`rdbev train URL` reads the torch Dataset over HTTP: the same run as from disk."""
    torch = pytest.importorskip("torch")
    server, folder = served
    assert open_dataset(folder / "good.zarr").splits().get("train")
    before = server.requests()
    remote = _train(server.url("good.zarr"), tmp_path / "remote")
    local = local_training
    assert remote["dataset"] == server.url("good.zarr")
    assert server.requests() > before
    assert local["dataset_id"] == remote["dataset_id"]
    assert [e["train_loss"] for e in local["epochs"]] == [e["train_loss"] for e in remote["epochs"]]
    for key, value in local["weights"].items():
        assert torch.equal(value, remote["weights"][key]), key
    line = CliRunner().invoke(
        cli, ["train", str(folder / "good.zarr"), "--storage-option", "anon=true", "-o", "x"]
    )
    assert line.exit_code == 1 and "apply to URLs only" in line.output
