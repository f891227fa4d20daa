"""`rdbev inspect` names what SMS ports carry, and says when a stream holds no cube."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner
from rdbev_cli.main import cli
from support.logs import SMALL_SHAPE
from support.real_data import UMRR_CAPTURE, real_file

from rdbev_data.ingest import inspect_logs
from rdbev_data.radar import (
    AppProtocol,
    PortHeader,
    encode_frame_datagrams,
    encode_port_header,
    encode_sms_header,
)
from rdbev_data.records import CubeFrame
from rdbev_data.sources import LogWriter

CUBE_PORT, TARGET_PORT, OTHER_PORT = 55555, 55556, 55557


def _port_datagram(port_id: int, counter: int, body: bytes = b"\0" * 16) -> bytes:
    payload = encode_port_header(PortHeader(port_id=port_id, port_size=24 + len(body))) + body
    return encode_sms_header(len(payload), AppProtocol.PORT_DATA, message_counter=counter) + payload


def _log_datagram(counter: int) -> bytes:
    text = b"sensor says hello"
    return encode_sms_header(len(text), AppProtocol.LOG, message_counter=counter) + text


def _capture(path):
    """One cube frame on CUBE_PORT, 5 target lists on TARGET_PORT, and on OTHER_PORT
    2 port-data datagrams of a port id no public document names plus 3 log messages."""
    rng = np.random.default_rng(0)
    cube = rng.integers(-99, 99, size=(*SMALL_SHAPE, 2), dtype=np.int16)
    frame = CubeFrame(cube=cube, frame_counter=7, sensor_time=1, time_ns=0)
    with LogWriter(path, "pcap") as w:
        t = 1_000_000
        for dg in encode_frame_datagrams(frame):
            w.write_datagram(t, CUBE_PORT, dg)
            t += 1000
        for i in range(5):
            w.write_datagram(t + i, TARGET_PORT, _port_datagram(66, i))
        for i in range(2):
            w.write_datagram(t + 10 + i, OTHER_PORT, _port_datagram(99, i))
        for i in range(3):
            w.write_datagram(t + 20 + i, OTHER_PORT, _log_datagram(2 + i))
    return path


def test_inspect_names_ports_and_says_which_hold_no_cube(tmp_path) -> None:
    (source,) = inspect_logs([_capture(tmp_path / "mixed.pcap")])["sources"]
    streams = {s["name"]: s for s in source["streams"]}
    sms = {p["udp_port"]: p for p in source["sms"]}

    cube_stream = streams[f"udp:{CUBE_PORT}"]
    assert cube_stream["decoder"] == "radar.CubeAssembler (SMS cube stream)"
    assert "carries" not in cube_stream
    assert sms[CUBE_PORT]["holds_cube"] is True
    assert sms[CUBE_PORT]["frames_complete"] == 1
    assert sms[CUBE_PORT]["port_names"] == {"5": "radar cube", "63": "cube bin properties"}
    assert sms[CUBE_PORT]["app_protocol_names"] == {"5": "debug stream"}

    targets = streams[f"udp:{TARGET_PORT}"]
    assert targets["kind"] == "radar-datagrams"
    assert targets["decoder"] == "none: SMS datagrams without a radar cube (target list)"
    assert targets["carries"] == (
        "port data (app protocol 8) x 5; target list (port id 66) x 5; no radar cube"
    )
    assert sms[TARGET_PORT]["holds_cube"] is False
    assert sms[TARGET_PORT]["frames_complete"] == sms[TARGET_PORT]["frames_incomplete"] == 0

    other = streams[f"udp:{OTHER_PORT}"]
    assert other["decoder"] == "none: SMS datagrams without a radar cube (unknown)"
    assert other["carries"] == (
        "log messages (app protocol 6) x 3, port data (app protocol 8) x 2; "
        "unknown (port id 99) x 2; no radar cube"
    )


def test_inspect_cli_prints_what_a_target_list_capture_carries(tmp_path) -> None:
    result = CliRunner().invoke(cli, ["inspect", str(_capture(tmp_path / "mixed.pcap"))])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    (stream,) = [line for line in lines if line.strip().startswith(f"udp:{TARGET_PORT}")]
    assert stream.endswith("-> none: SMS datagrams without a radar cube (target list)")
    (port,) = [line for line in lines if f"SMS udp:{TARGET_PORT}:" in line]
    assert port.endswith("target list (port id 66) x 5; no radar cube")
    (cube,) = [line for line in lines if f"SMS udp:{CUBE_PORT}:" in line]
    assert cube.endswith("cube frames 1 complete / 0 incomplete")


def test_inspect_real_target_list_capture_says_it_holds_no_cube() -> None:
    capture = real_file(UMRR_CAPTURE)
    result = CliRunner().invoke(cli, ["inspect", str(capture), "--json", "-"])
    assert result.exit_code == 0, result.output
    (source,) = json.loads(result.output)["sources"]
    radar = {s["name"]: s for s in source["streams"]}["udp:55555"]
    assert radar["decoder"] == "none: SMS datagrams without a radar cube (target list)"
    assert radar["carries"] == (
        "port data (app protocol 8) x 2047; target list (port id 66) x 2047; no radar cube"
    )
    (sms,) = source["sms"]
    assert (sms["udp_port"], sms["holds_cube"]) == (55555, False)
    assert sms["port_names"] == {"66": "target list"}
