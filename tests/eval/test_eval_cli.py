"""`rdbev baselines` and `rdbev eval` through click, on an in-memory dataset."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli
from support.fakes import FakeDataset, fake_dataset

from rdbev_data.config import GridSpec


@pytest.fixture
def fake_ds(monkeypatch: pytest.MonkeyPatch) -> FakeDataset:
    rng = np.random.default_rng(0)
    ds = fake_dataset(rng, GridSpec(res_m=2.0), {"t": "train", "v": "val"}, n_frames=10, cubes=True)
    monkeypatch.setattr("rdbev_data.store.open_dataset", lambda location, storage_options=None: ds)
    return ds


def _run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(cli, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_baselines_then_eval(tmp_path: Path, fake_ds: FakeDataset) -> None:
    prior, energy = str(tmp_path / "prior.zarr"), str(tmp_path / "energy.zarr")
    code, out, _ = _run(
        "baselines", "fake.zarr", "--res", "2.0", "--method", "random-prior", "-o", prior
    )
    assert code == 0 and out.startswith(
        f"wrote {prior}: random-prior at 2.0 m for split val, 1 sequences, 10 frames"
    )
    code, out, _ = _run(
        "baselines",
        "fake.zarr",
        "--res",
        "2.0",
        "--method",
        "range-energy",
        "-o",
        energy,
        "--split",
        "all",
        "--json",
        "-",
    )
    summary = json.loads(out)
    assert code == 0 and summary["sequences"] == 2 and summary["frames"] == 20
    assert summary["producer"]["name"] == "range-energy"

    code, out, _ = _run("eval", "fake.zarr", prior, "--res", "2.0")
    assert code == 0
    assert "Random prior" in out and "Overall" in out and "Edges (15-32 deg)" in out

    json_file = tmp_path / "r.json"
    plots = tmp_path / "figs"
    code, out, err = _run(
        "eval",
        "fake.zarr",
        prior,
        energy,
        "--res",
        "2.0",
        "--markdown",
        "--json",
        str(json_file),
        "--plots",
        str(plots),
        "--digits",
        "3",
    )
    assert code == 0
    assert (
        "| Random prior |" in out and "| Range-energy projection |" in out and "Overall" not in out
    )
    data = json.loads(json_file.read_text())
    assert [d["method"] for d in data] == ["Random prior", "Range-energy projection"]
    assert data[0]["curve"]["recall"] and set(data[0]["bands"]) == {
        "0-20m",
        "20-40m",
        "40-60m",
        "0-15deg",
        "15-32deg",
    }
    assert sorted(p.name for p in plots.iterdir()) == [
        "pr_bands_random-prior.png",
        "pr_bands_range-energy-projection.png",
        "pr_overall.png",
    ]
    assert "wrote" in err

    code, out, _ = _run("eval", "fake.zarr", prior, "--res", "2.0", "--json", "-")
    assert code == 0 and json.loads(out)["method"] == "Random prior"


def test_cli_errors_are_one_line(tmp_path: Path, fake_ds: FakeDataset) -> None:
    prior = str(tmp_path / "prior.zarr")
    assert (
        _run("baselines", "fake.zarr", "--res", "2.0", "--method", "random-prior", "-o", prior)[0]
        == 0
    )
    code, _, err = _run(
        "baselines", "fake.zarr", "--res", "2.0", "--method", "random-prior", "-o", prior
    )
    assert code == 1 and err.startswith("error: ") and "--overwrite" in err and err.count("\n") == 1
    code, _, err = _run("eval", "fake.zarr", prior, "--res", "0.5")
    assert code == 1 and "predictions are for resolution 2.0 m, not 0.5 m" in err
    code, _, err = _run("eval", "fake.zarr", str(tmp_path / "nope.zarr"), "--res", "2.0")
    assert code == 1 and "no predictions store here" in err and "Traceback" not in err
    code, _, err = _run("eval", "fake.zarr", prior, "--storage-option", "anon")
    assert code == 1 and "is not KEY=VALUE" in err
    code, _, _ = _run("eval", "fake.zarr")
    assert code == 2
    code, _, _ = _run("baselines", "fake.zarr", "--method", "oracle", "-o", prior)
    assert code == 2


def test_help_has_examples() -> None:
    for name in ("eval", "baselines"):
        code, out, _ = _run(name, "--help")
        assert code == 0 and "Examples:" in out and f"rdbev {name} drive.zarr" in out
