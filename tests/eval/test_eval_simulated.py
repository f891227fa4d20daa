"""Both baselines and the tables on a simulated drive (simulate -> ingest -> labels)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli

from rdbev_data.config import GridSpec
from rdbev_data.eval import evaluate, format_report, run_baseline
from rdbev_data.labels import FrameLabeler
from rdbev_data.store import consolidate, open_dataset, write_labels


def _invoke(*args: str) -> str:
    result = CliRunner().invoke(cli, list(args))
    assert result.exit_code == 0, result.output
    return result.stdout


@pytest.mark.slow
def test_baselines_on_simulated_drive(tmp_path: Path) -> None:
    logs, dataset = tmp_path / "logs", tmp_path / "drive.zarr"
    _invoke(
        "simulate", str(logs), "--sequences", "2", "--seconds", "0.6", "--lidar-decimation", "8"
    )
    _invoke(
        "ingest",
        *map(str, sorted(logs.glob("*.mcap"))),
        "--rig",
        str(logs / "rig.toml"),
        "-o",
        str(dataset),
    )
    ds = open_dataset(dataset)
    grid = GridSpec(res_m=0.5)
    labeler = FrameLabeler(grid=grid, radar=ds.rig.radar, config=ds.rig.labels)
    for info in ds.sequences():
        seq = ds.sequence(info.id)
        states = (labeler.label(seq.points(i)) for i in range(info.n_frames))
        write_labels(dataset, info.id, grid.key, states, {"grid": grid.to_dict(), "stats": {}})
    consolidate(dataset)
    ds = open_dataset(dataset)
    assert ds.sequences("train") and ds.sequences("val")

    prior = evaluate(ds, run_baseline(ds, 0.5, "random-prior", tmp_path / "prior.zarr"), 0.5)
    energy = evaluate(ds, run_baseline(ds, 0.5, "range-energy", tmp_path / "energy.zarr"), 0.5)
    val = np.concatenate(
        [np.asarray(ds.sequence(s.id).labels("0.5")[:]) for s in ds.sequences("val")]
    )
    assert prior.ap == pytest.approx(np.sum(val == 3) / np.sum(val >= 2), abs=1e-12)
    assert energy.ap is not None and energy.threshold is not None and energy.uhr is not None
    assert energy.cells == prior.cells > 0 and energy.unknown_cells > 0
    text = format_report([prior, energy])
    assert "Random prior" in text and "Range-energy projection" in text
    out = _invoke("eval", str(dataset), str(tmp_path / "energy.zarr"), "--markdown")
    assert "| 40-60 m |" in out and "| Overall |" in out
