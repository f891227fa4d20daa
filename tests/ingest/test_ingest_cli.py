"""`rdbev inspect` and `rdbev ingest` as a user runs them."""

from __future__ import annotations

import json

from click.testing import CliRunner
from rdbev_cli.main import cli
from support.logs import write_log, write_rig
from support.real_data import UMRR_CAPTURE, real_file


def test_inspect_real_umrr_capture() -> None:
    capture = real_file(UMRR_CAPTURE)
    result = CliRunner().invoke(cli, ["inspect", str(capture), "--json", "-"])
    assert result.exit_code == 0, result.output
    (source,) = json.loads(result.output)["sources"]
    assert source["format"] == "pcap"
    (sms,) = [p for p in source["sms"] if p["udp_port"] == 55555]
    assert sms["datagrams"] == 2047
    assert sms["bad_datagrams"] == 0 and sms["crc_errors"] == 0
    assert sms["app_protocols"] == {"8": 2047}
    assert sms["port_ids"] == {"66": 2047}
    assert sms["frames_complete"] == 0 and sms["frames_incomplete"] == 0
    names = {s["name"]: s for s in source["streams"]}
    assert names["udp:55555"]["kind"] == "radar-datagrams"
    assert names["udp:55555"]["count"] == 2047


def test_inspect_and_ingest_simulated_style_folder(tmp_path) -> None:
    log = write_log(tmp_path / "drive.mcap", "mcap", seconds=1.0)
    rig = write_rig(tmp_path / "rig.toml")
    runner = CliRunner()
    result = runner.invoke(cli, ["inspect", str(log.path), "--json", "-"])
    assert result.exit_code == 0, result.output
    streams = json.loads(result.output)["sources"][0]["streams"]
    kinds = {s["name"]: s["kind"] for s in streams}
    assert kinds == {"/radar/packets": "radar-datagrams", "/lidar/points": "lidar-points"}
    (sms,) = json.loads(result.output)["sources"][0]["sms"]
    assert sms["frames_complete"] == 18

    out = tmp_path / "ds.zarr"
    result = runner.invoke(
        cli,
        [
            "ingest",
            str(log.path),
            str(rig),
            "--rig",
            str(rig),
            "-o",
            str(out),
            "--json",
            str(tmp_path / "report.json"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "wrote 10 frames in 1 sequences" in result.output
    assert "skipped input: " in result.output and "rig.toml" in result.output
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["frames"] == 10
    result = runner.invoke(cli, ["validate", str(out)])
    assert result.exit_code == 0, result.output


def test_bad_input_is_one_line_exit_1(tmp_path) -> None:
    bogus = tmp_path / "garbage.mcap"
    bogus.write_bytes(b"\x00" * 100)
    result = CliRunner().invoke(cli, ["ingest", str(bogus), "-o", str(tmp_path / "ds.zarr")])
    assert result.exit_code == 1
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "garbage.mcap" in lines[0]
    assert "Traceback" not in result.output

    rig = tmp_path / "rig.toml"
    rig.write_text("[radar]\nbogus = 1\n")
    result = CliRunner().invoke(
        cli, ["ingest", str(bogus), "--rig", str(rig), "-o", str(tmp_path / "x")]
    )
    assert result.exit_code == 1
    assert "unknown key(s) 'bogus' in [radar]" in result.output
