"""Ingest takes the radar's time offset off its stamps before pairing and records it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli
from support.logs import small_rig, write_log

from rdbev_data.config import RadarConfig, rig_to_toml, with_radar
from rdbev_data.errors import ConfigError
from rdbev_data.store import open_dataset, validate_dataset
from rdbev_data.sync import on_lidar_clock, pair_frames


@pytest.mark.parametrize("how", ["option", "rig"])
def test_offset_is_subtracted_before_pairing_and_recorded(tmp_path, how: str) -> None:
    log = write_log(tmp_path / "drive.mcap", "mcap", seconds=1.0)
    offset_ms = 41.5
    rig = small_rig()
    args = ["ingest", str(log.path), "-o", str(tmp_path / "ds.zarr")]
    if how == "rig":
        rig = with_radar(rig, time_offset_ms=offset_ms)
    else:
        args += ["--radar-time-offset-ms", str(offset_ms)]
    (tmp_path / "rig.toml").write_text(rig_to_toml(rig))
    result = CliRunner().invoke(cli, [*args, "--rig", str(tmp_path / "rig.toml")])
    assert result.exit_code == 0, result.output

    dataset = open_dataset(tmp_path / "ds.zarr")
    assert dataset.rig.radar.time_offset_ms == offset_ms
    assert dataset.record["rig"]["radar"]["time_offset_ms"] == offset_ms
    (info,) = dataset.sequences()
    seq = dataset.sequence(info.id)
    raw = np.asarray(log.radar_times, np.int64)
    shifted = raw - 41_500_000
    expected = pair_frames(shifted, np.asarray(log.lidar_times, np.int64), 27_777_778)
    plain = pair_frames(raw, np.asarray(log.lidar_times, np.int64), 27_777_778)
    assert not np.array_equal(plain.radar_index, expected.radar_index)  # the offset matters
    assert np.array_equal(seq.radar_time_ns, shifted[expected.radar_index])
    assert np.array_equal(seq.lidar_time_ns, np.asarray(log.lidar_times)[expected.lidar_index])
    assert np.abs(seq.radar_time_ns - seq.lidar_time_ns).max() < 28_000_000
    assert validate_dataset(tmp_path / "ds.zarr") == []


def test_offset_helpers_check_their_input() -> None:
    times = np.array([10, 20], np.int64)
    assert np.array_equal(on_lidar_clock(times, 5), [5, 15])
    with pytest.raises(ConfigError, match="must be an integer"):
        on_lidar_clock(times, 1.5)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="time_offset_ms"):
        replace(RadarConfig(), time_offset_ms=float("nan"))
    with pytest.raises(ConfigError, match="unknown radar field"):
        with_radar(small_rig(), time_offset=3.0)
