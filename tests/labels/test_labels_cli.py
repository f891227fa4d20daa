"""``rdbev labels``: report, JSON, options, help and one-line errors."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from click.testing import CliRunner
from rdbev_cli.main import cli

from rdbev_data.store import open_dataset


def _run(*args: str):
    return CliRunner().invoke(cli, ["labels", *args])


def test_labels_cli_reports_per_sequence(labels_dataset: Callable[..., Path]) -> None:
    path = labels_dataset()
    result = _run(str(path), "--res", "0.5")
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[0].startswith("labels at 0.5 m (120 x 152) in ")
    assert "3 sequences labelled, 0 already done" in lines[0]
    assert lines[2].split()[:3] == ["seq-a", "labelled", "6"]
    assert lines[-1].split()[:2] == ["all", "13"]
    again = _run(str(path), "--res", "0.5")
    assert "0 sequences labelled, 3 already done" in again.output


def test_labels_cli_json_and_options(labels_dataset: Callable[..., Path]) -> None:
    path = labels_dataset()
    result = _run(
        str(path),
        "--res",
        "1.0",
        "--ground",
        "plane",
        "--ground-z",
        "-1.7",
        "--bin-deg",
        "0.1",
        "--occluded-occupied-observed",
        "--json",
        "-",
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["res"] == "1.0" and data["sequences_labelled"] == 3
    assert data["label_config"] == {
        "ground": "plane",
        "ground_z_m": -1.7,
        "plane_distance_m": 0.2,
        "bin_deg": 0.1,
        "occluded_occupied_observed": True,
    }
    assert [s["id"] for s in data["sequences"]] == ["seq-a", "seq-b", "seq-c"]
    assert 0 < data["overall"]["pos_frac"] < 1
    attrs = open_dataset(path).sequence("seq-c").label_attrs("1.0")
    assert attrs["label_config"]["ground"] == "plane"
    # another configuration without --overwrite: one line, exit 1
    result = _run(str(path), "--res", "1.0")
    assert result.exit_code == 1
    assert result.output.count("\n") == 1 and "pass --overwrite" in result.output
    result = _run(str(path), "--res", "1.0", "--overwrite", "--workers", "1", "--json", "-")
    assert result.exit_code == 0 and json.loads(result.output)["label_config"]["ground"] == "height"


def test_labels_cli_help_and_bad_input(tmp_path: Path) -> None:
    help_text = _run("--help").output
    assert "Examples:" in help_text and "rdbev labels drive.zarr --res 0.35" in help_text
    result = _run(str(tmp_path / "missing.zarr"), "--res", "0.5")
    assert result.exit_code == 1
    assert result.output.startswith("error: ") and result.output.count("\n") == 1
    assert _run(str(tmp_path), "--res", "0.5", "--ground", "lidar").exit_code == 2
    assert _run(str(tmp_path)).exit_code == 2  # --res is required
    # --workers is checked by the library: one error line, not a usage error (the
    # missing dataset is reported first here; tests/parallel checks the --workers line).
    result = _run(str(tmp_path), "--res", "0.5", "--workers", "0")
    assert result.exit_code == 1 and result.output.count("\n") == 1
