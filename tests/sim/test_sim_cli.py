"""``rdbev simulate`` and the --faults and --mount-error texts."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli

from rdbev_data.config import rig_to_toml
from rdbev_data.errors import SimError
from rdbev_data.radar import FaultSpec
from rdbev_data.sim import parse_fault_spec, parse_mount_error

from .small import SMALL_RIG


def test_parse_fault_spec() -> None:
    spec = parse_fault_spec("drop=0.01, dup=0.005,reorder=0.01,corrupt=0.001,distance=5")
    assert spec == FaultSpec(
        drop=0.01, duplicate=0.005, reorder=0.01, corrupt=0.001, max_reorder_distance=5
    )
    assert parse_fault_spec("truncate=0.1,") == FaultSpec(truncate=0.1)


# Each branch of the parser both share (no "=", unknown key, a field twice, by an alias or
# by name, no number, nothing given), then each one's own checks of the values.
@pytest.mark.parametrize(
    ("parse", "text", "match"),
    [
        (parse_fault_spec, "drop", "not KEY=VALUE"),
        (parse_fault_spec, "drop=abc", "is not a number"),
        (parse_fault_spec, "dup=0.1,duplicate=0.2", "given twice"),
        (parse_fault_spec, ",", "no faults"),
        (parse_fault_spec, "drop=2", "probability"),
        (parse_mount_error, "yaw=1", "not KEY=VALUE"),
        (parse_mount_error, "x_m=a", "not a number"),
        (parse_mount_error, "x_m=1,x_m=2", "given twice"),
        (parse_mount_error, ",", "no mount error"),
        (parse_mount_error, "y_m=9", "out of range"),
        (parse_mount_error, "y_m=nan", "finite"),
    ],
)
def test_fault_and_mount_error_texts_are_checked(
    parse: Callable[[str], object], text: str, match: str
) -> None:
    with pytest.raises(SimError, match=match):
        parse(text)


def _small_rig(tmp_path: Path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(rig_to_toml(SMALL_RIG))
    return path


def test_help_has_an_example() -> None:
    result = CliRunner().invoke(cli, ["simulate", "--help"])
    assert result.exit_code == 0
    assert "Example: rdbev simulate" in result.output and "--faults" in result.output


def test_simulate_command_writes_logs_and_reports(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    args = [
        "simulate",
        str(out),
        "--sequences",
        "2",
        "--seconds",
        "0.12",
        "--rig",
        str(_small_rig(tmp_path)),
        "--lidar-decimation",
        "12",
        "--faults",
        "drop=0.05",
    ]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert "simulated 2 sequences" in result.output and "faults injected: dropped" in result.output
    assert f"rdbev ingest {out}/* --rig {out}/rig.toml" in result.output
    assert (out / "seq_0000.mcap").is_file() and (out / "seq_0001.mcap").is_file()
    assert (out / "truth" / "seq_0001.npz").is_file() and (out / "rig.toml").is_file()

    again = CliRunner().invoke(cli, args)
    assert again.exit_code == 1
    assert again.output.count("\n") == 1 and "exists; pass --overwrite" in again.output

    json_run = CliRunner().invoke(cli, [*args, "--overwrite", "--json", "-", "--format", "pcap"])
    assert json_run.exit_code == 0, json_run.output
    report = json.loads(json_run.output)
    assert report["format"] == "pcap" and report["totals"]["radar_frames"] == 4
    assert (out / "seq_0000" / "radar.pcap").is_file()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--faults", "drop=x"], "error: fault drop='x' is not a number"),
        (["--sequences", "0"], "error: sequences = 0 must be an integer >= 1"),
        (["--lidar-decimation", "0"], "error: lidar azimuth_decimation = 0"),
        (["--mount-error", "yaw=2"], "error: mount error 'yaw=2' is not KEY=VALUE"),
        (["--mount-error", "yaw_deg=90"], "error: mount error {'yaw_deg': 90.0"),
        (["--clock-offset-ms", "5000"], "error: clock_offset_s = 5.0 must be"),
    ],
)
def test_bad_options_give_one_error_line(tmp_path: Path, extra: list[str], message: str) -> None:
    result = CliRunner().invoke(cli, ["simulate", str(tmp_path / "x"), *extra])
    assert result.exit_code == 1
    assert result.output.startswith(message) and result.output.count("\n") == 1


def test_bad_rig_file_is_one_error_line(tmp_path: Path) -> None:
    rig = tmp_path / "rig.toml"
    rig.write_text("[radar]\nn_rangee = 3\n")
    result = CliRunner().invoke(cli, ["simulate", str(tmp_path / "x"), "--rig", str(rig)])
    assert result.exit_code == 1 and "unknown key(s) 'n_rangee'" in result.output


def test_rig_errors_are_logged_but_not_written_to_the_rig(tmp_path: Path) -> None:
    out = tmp_path / "wrong"
    args = ["simulate", str(out), "--sequences", "1", "--seconds", "0.12"]
    args += ["--rig", str(_small_rig(tmp_path)), "--lidar-decimation", "12"]
    args += ["--mount-error", "yaw_deg=2,y_m=0.3", "--clock-offset-ms", "60", "--mirror-rx"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert "rig errors injected" in result.output and "clock offset 60 ms" in result.output
    report = json.loads((out / "simulation.json").read_text())
    errors = report["rig_errors"]
    assert errors["mount_error"] == {"yaw_deg": 2.0, "x_m": 0.0, "y_m": 0.3}
    assert errors["mirror_rx"] is True and errors["clock_offset_ms"] == 60.0
    assert errors["true_radar"]["yaw_deg"] == 2.0 and errors["true_radar"]["y_m"] == 0.3
    # The written rig is the nominal one.
    from rdbev_data.config import load_rig

    rig = load_rig(out / "rig.toml")
    assert rig.radar.yaw_deg == 0.0 and rig.radar.y_m == 0.0
    assert list(rig.radar.rx_positions_m) == sorted(rig.radar.rx_positions_m)
