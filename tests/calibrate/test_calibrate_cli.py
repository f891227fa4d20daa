"""``rdbev calibrate`` end to end on small simulations: the report, its schema, the
written rig, and data that cannot support an estimate."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from jsonschema import Draft202012Validator
from rdbev_cli.main import cli

from rdbev_data import calibrate
from rdbev_data.calibrate._evidence import sequence_evidence
from rdbev_data.config import load_rig
from rdbev_data.store import open_dataset

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def wrong_report(rig_error_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("calib-out")
    result = CliRunner().invoke(
        cli,
        [
            "calibrate",
            str(rig_error_dataset),
            "--json",
            str(out / "report.json"),
            "--write-rig",
            str(out / "fixed.toml"),
        ],
    )
    assert result.exit_code == 0, result.output
    report = json.loads((out / "report.json").read_text())
    report["_text"] = result.output
    report["_rig"] = str(out / "fixed.toml")
    return report


def _truth(dataset: Path) -> dict:
    """What the simulator injected (``simulation.json`` beside the logs)."""
    logs = dataset.parent / dataset.name.replace(".zarr", "-logs")
    return json.loads((logs / "simulation.json").read_text())["rig_errors"]


# The bounds: yaw within 0.25 deg, y within 0.1 m, the offset within 10 ms.
YAW_DEG, Y_M, OFFSET_MS = 0.25, 0.1, 10.0


def test_rig_errors_are_found_and_judged(wrong_report: dict, rig_error_dataset: Path) -> None:
    truth = _truth(rig_error_dataset)
    assert truth["time_offset_ms"] == 60.0 and truth["true_radar"]["yaw_deg"] == 2.0
    offset = wrong_report["time_offset_ms"]
    assert offset["rig"] == 0.0 and offset["verdict"] == "recalibrate"
    assert abs(offset["estimate"] - truth["time_offset_ms"]) < OFFSET_MS
    yaw = wrong_report["yaw_deg"]
    assert yaw["verdict"] == "recalibrate"
    assert abs(yaw["estimate"] - truth["true_radar"]["yaw_deg"]) < YAW_DEG
    y = wrong_report["y_m"]
    assert y["verdict"] == "recalibrate" and abs(y["estimate"] - truth["true_radar"]["y_m"]) < Y_M
    assert abs(wrong_report["x_m"]["estimate"] - truth["true_radar"]["x_m"]) < 0.15
    assert wrong_report["azimuth_mirrored"] is False
    assert wrong_report["verdict"] == "recalibrate"
    agreement = wrong_report["agreement_db"]
    assert agreement["estimate"] > agreement["rig"]
    (seq,) = wrong_report["sequences"]
    n_frames = sum(i.n_frames for i in open_dataset(rig_error_dataset).sequences())
    assert seq["frames"] == wrong_report["frames"] == n_frames > 50
    text = wrong_report["_text"]
    assert "time_offset_ms" in text and "recalibrate: the corrected rig is written to" in text


def test_a_right_rig_is_ok(clean_dataset: Path) -> None:
    truth = _truth(clean_dataset)
    data = calibrate.calibrate(clean_dataset).to_dict()
    assert abs(data["time_offset_ms"]["estimate"] - truth["time_offset_ms"]) < OFFSET_MS
    assert abs(data["yaw_deg"]["estimate"] - truth["true_radar"]["yaw_deg"]) < YAW_DEG
    assert abs(data["y_m"]["estimate"] - truth["true_radar"]["y_m"]) < Y_M
    assert abs(data["x_m"]["estimate"] - truth["true_radar"]["x_m"]) < 0.15
    for key in calibrate.QUANTITIES:
        assert data[key]["verdict"] == "ok", (key, data[key])
    assert data["azimuth_mirrored"] is False and data["verdict"] == "ok"


def test_mirrored_rx_are_found_and_written(mirrored_dataset: Path, tmp_path: Path) -> None:
    assert _truth(mirrored_dataset)["mirror_rx"] is True
    result = CliRunner().invoke(
        cli,
        [
            "calibrate",
            str(mirrored_dataset),
            "--json",
            "-",
            "--write-rig",
            str(tmp_path / "fixed.toml"),
        ],
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["azimuth_mirrored"] is True and data["verdict"] == "recalibrate"
    rig = open_dataset(mirrored_dataset).rig
    fixed = load_rig(tmp_path / "fixed.toml")
    assert fixed.radar.rx_positions_m == tuple(reversed(rig.radar.rx_positions_m))
    assert fixed.radar.rx_positions_m != rig.radar.rx_positions_m


def test_report_follows_its_schema(wrong_report: dict) -> None:
    data = {k: v for k, v in wrong_report.items() if not k.startswith("_")}
    Draft202012Validator.check_schema(calibrate.report_schema())
    assert calibrate.report_problems(data) == []
    broken = json.loads(json.dumps(data))
    broken["yaw_deg"]["verdict"] = "insufficient data"  # but an estimate is given
    assert any("yaw_deg" in p for p in calibrate.report_problems(broken))
    del broken["x_m"]
    assert any("'x_m' is a required property" in p for p in calibrate.report_problems(broken))


def test_written_rig_holds_the_estimates(wrong_report: dict, rig_error_dataset: Path) -> None:
    rig = open_dataset(rig_error_dataset).rig
    fixed = load_rig(wrong_report["_rig"])
    for key, (field, _) in calibrate.QUANTITIES.items():
        assert getattr(fixed.radar, field) == pytest.approx(wrong_report[key]["estimate"], abs=0.06)
        assert getattr(fixed.radar, field) != getattr(rig.radar, field)
    assert fixed.radar.rx_positions_m == rig.radar.rx_positions_m  # not mirrored
    # Everything else of the rig is kept as it was.
    same = calibrate.calibrated_rig(fixed, _no_estimates(wrong_report))
    assert same == fixed


def _no_estimates(report: dict) -> calibrate.CalibrationReport:
    """A report that estimated nothing (every quantity insufficient, not mirrored)."""
    quantities = {
        key: calibrate.Estimate(None, None, report[key]["rig"], "insufficient data", "none")
        for key in calibrate.QUANTITIES
    }
    pooled = calibrate.SequenceCalibration(
        "all", 0, quantities, False, {"rig": None, "estimate": None}
    )
    return calibrate.CalibrationReport("x", "0.5", "all", pooled)


def test_workers_give_the_same_estimates_as_a_serial_run(two_drives_dataset: Path) -> None:
    def estimates(workers: int) -> dict:
        data = calibrate.calibrate(two_drives_dataset, workers=workers).to_dict()
        del data["seconds"]
        return data

    serial = estimates(1)
    assert len(serial["sequences"]) == 2 and serial["frames"] > 20
    assert estimates(2) == serial


def test_standing_still_gives_no_time_offset(standing_dataset: Path) -> None:
    data = calibrate.calibrate(standing_dataset).to_dict()
    offset = data["time_offset_ms"]
    assert offset["estimate"] is None and offset["verdict"] == "insufficient data"
    assert "speed hardly changes" in offset["reason"]
    assert data["yaw_deg"]["verdict"] in ("ok", "insufficient data")
    assert data["verdict"] != "recalibrate"
    assert calibrate.report_problems(data) == []


def test_too_short_a_drive_is_insufficient_data(short_dataset: Path) -> None:
    result = CliRunner().invoke(cli, ["calibrate", str(short_dataset), "--json", "-"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    for key in calibrate.QUANTITIES:
        assert data[key]["verdict"] == "insufficient data" and data[key]["reason"]
    assert data["verdict"] == "insufficient data"
    text = CliRunner().invoke(cli, ["calibrate", str(short_dataset)]).output
    assert text.splitlines()[-1].startswith("insufficient data for yaw_deg")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([], "has no labels at 0.5 m"),
        (["--res", "0.35"], "has no labels at 0.35 m"),
        (["--workers", "0"], "--workers 0 must be"),
    ],
)
def test_bad_input_is_one_error_line(
    unlabelled_dataset: Path, args: list[str], message: str
) -> None:
    result = CliRunner().invoke(cli, ["calibrate", str(unlabelled_dataset), *args])
    assert result.exit_code == 1
    assert result.output.startswith("error: ") and result.output.count("\n") == 1
    assert message in result.output


def test_a_split_without_sequences_is_one_error_line(unlabelled_dataset: Path) -> None:
    from rdbev_data.store import open_dataset

    (info,) = open_dataset(unlabelled_dataset).sequences()
    other = "val" if info.split == "train" else "train"
    result = CliRunner().invoke(cli, ["calibrate", str(unlabelled_dataset), "--split", other])
    assert result.exit_code == 1 and result.output.count("\n") == 1
    assert f"no {other} sequences" in result.output


def test_missing_dataset_is_one_error_line(tmp_path: Path) -> None:
    result = CliRunner().invoke(cli, ["calibrate", str(tmp_path / "none.zarr")])
    assert result.exit_code == 1 and result.output.count("\n") == 1


def test_rig_into_a_missing_folder_is_refused_before_any_work(
    unlabelled_dataset: Path, tmp_path: Path
) -> None:
    target = tmp_path / "none" / "fixed.toml"
    args = ["calibrate", str(unlabelled_dataset), "--write-rig", str(target)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2 and "does not exist; create it first" in result.output
    assert "Traceback" not in result.output and not target.parent.exists()


def test_write_rig_replaces_a_file_whole(tmp_path: Path) -> None:
    from rdbev_data.calibrate import write_rig
    from rdbev_data.config import default_rig
    from rdbev_data.errors import ConfigError

    target = tmp_path / "rig.toml"
    target.write_text("old")
    write_rig(target, default_rig())
    assert load_rig(target) == default_rig() and list(tmp_path.iterdir()) == [target]
    with pytest.raises(ConfigError, match="cannot write the rig"):
        write_rig(tmp_path / "none" / "rig.toml", default_rig())


def test_a_mount_stride_reads_every_kth_frame_for_the_mount(clean_dataset: Path) -> None:
    """Past the mount's frame budget every k-th frame's maps and cells are kept; every
    frame's radar speed still is."""
    dataset = open_dataset(str(clean_dataset))
    info = dataset.sequences()[0]
    radar = dataset.rig.radar
    every = sequence_evidence(str(clean_dataset), info.id, "0.5", radar, 1.0)
    third = sequence_evidence(str(clean_dataset), info.id, "0.5", radar, 1.0, None, 3)
    assert every.mount.n_frames == info.n_frames
    assert third.mount.n_frames == -(-info.n_frames // 3)
    # (ICP runs threaded: its last bits may differ from run to run)
    np.testing.assert_allclose(third.radar_speed_mps, every.radar_speed_mps, rtol=1e-9)
    np.testing.assert_array_equal(third.mount.maps, every.mount.maps[::3])
    np.testing.assert_array_equal(third.mount.dt_s, every.mount.dt_s[::3])
    keep = every.mount.cell_frame % 3 == 0
    np.testing.assert_array_equal(third.mount.cells_xy, every.mount.cells_xy[keep])
    assert np.isfinite(every.radar_speed_mps[1:]).all()


def test_calibrate_keeps_the_mount_within_its_frame_budget(
    clean_dataset: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import rdbev_data.calibrate._run as run

    strides = []

    def gather(*args, progress=None):  # type: ignore[no-untyped-def]
        strides.append(args[6])
        return sequence_evidence(*args, progress=progress)

    monkeypatch.setattr(run, "MOUNT_FRAME_BUDGET", 30)
    monkeypatch.setattr(run, "sequence_evidence", gather)
    report = run.calibrate(clean_dataset).to_dict()
    frames = open_dataset(str(clean_dataset)).n_frames
    assert strides == [-(-frames // 30)] and strides[0] > 1
    assert report["frames"] == frames
    assert report["time_offset_ms"]["estimate"] is not None
    assert report["yaw_deg"]["estimate"] is not None, report["yaw_deg"]
