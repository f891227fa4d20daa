"""docs/RADAR_WIRE_FORMAT.md against the code: every header table's offsets and sizes
read back the fields the encoders write, and the numbers the page states hold."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np
import pytest
from support.real_data import UMRR_CAPTURE, real_file

from rdbev_data.radar import (
    MAX_CUBE_BYTES,
    AppProtocol,
    CubeHeader,
    DebugHeader,
    PortHeader,
    crc16_ccitt_false,
    encode_cube_header,
    encode_debug_header,
    encode_frame_datagrams,
    encode_port_header,
    encode_sms_header,
    parse_port_header,
    parse_sms_header,
)
from rdbev_data.records import CubeFrame
from rdbev_data.sources import open_log

DOC = (Path(__file__).resolve().parents[2] / "docs" / "RADAR_WIRE_FORMAT.md").read_text("utf-8")
_FMT = {1: "B", 2: "H", 4: "I", 8: "Q", "i8": "b", "i16": "h", "i32": "i", "f32": "f"}


def table(heading: str) -> list[tuple[int, str]]:
    """(offset, size or type) of each row of the first table under ``heading``."""
    section = DOC.split(f"## {heading}", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0].isdigit():
            rows.append((int(cells[0]), cells[1]))
        elif rows and not line.startswith("|"):
            break
    return rows


def read(buf: bytes, offset: int, kind: str, big: bool = True) -> int | float:
    code = _FMT[int(kind)] if kind.isdigit() else _FMT[kind]
    return struct.unpack_from((">" if big else "<") + code, buf, offset)[0]


def test_transport_header_table() -> None:
    rows = table("Layer 1: the SMS transport header")
    fixed = rows[:6]
    assert [(o, s) for o, s in fixed] == [
        (0, "1"),
        (1, "1"),
        (2, "1"),
        (3, "2"),
        (5, "1"),
        (6, "4"),
    ]
    head = encode_sms_header(300, AppProtocol.DEBUG, message_counter=0x1234, client_id=0xA1B2C3D4)
    values = [read(head, o, s) for o, s in fixed]
    h = parse_sms_header(head + bytes(300))
    assert values == [0x7E, h.version, h.header_length, 300, AppProtocol.DEBUG, h.flags]
    assert h.header_length == 18 and rows[6] == (10, "0-10")  # the optional fields
    assert "| H - 2 | 2 | header CRC" in DOC
    assert read(head, 10, "2") == 0x1234 and read(head, 12, "4") == 0xA1B2C3D4
    assert read(head, 16, "2") == crc16_ccitt_false(head[:16])


def test_debug_header_table() -> None:
    rows = table("Layer 2: the debug header")[:3]
    assert rows == [(0, "4"), (4, "1"), (5, "1")]
    raw = encode_debug_header(DebugHeader(frame_counter=0x01020304, flags=3, frame_delay=9))
    assert [read(raw, o, s) for o, s in rows] == [0x01020304, 3, 9]


def test_port_header_table() -> None:
    rows = table("Layer 3a: the generic port header")
    header = PortHeader(5, 2, 1, 0x0102030405060708, 1000, 2, 3, 4, 5)
    raw = encode_port_header(header)
    kinds = {0: "4", 4: "i16", 6: "i16", 8: "8", 16: "4"}
    values = [read(raw, o, kinds.get(o, s)) for o, s in rows]
    assert [o for o, _ in rows] == [0, 4, 6, 8, 16, 20, 21, 22, 23]
    assert values == [5, 2, 1, 0x0102030405060708, 1000, 2, 3, 4, 5]
    assert sum(int(s) for _, s in rows) == len(raw) == 24


@pytest.mark.parametrize("little", [False, True])
def test_cube_header_table(little: bool) -> None:
    rows = table("Layer 3b: the cube header")
    fields = [
        "imag_offset",
        "real_offset",
        "range_stride",
        "doppler_stride",
        "rx_stride",
        "chirp_stride",
        "n_range",
        "first_range_gate",
        "n_doppler",
        "n_rx",
        "n_chirp",
        "element_size",
        "element_type",
    ]
    header = CubeHeader(*range(11, 24), padding_bytes=7)
    raw = encode_cube_header(header, little_endian=little)
    assert len(raw) == 40
    named = [(o, t) for o, t in rows if t != "5"]  # the reserved bytes
    got = [read(raw, o, t, big=not little) for o, t in named]
    assert got == [getattr(header, f) for f in fields] + [7]
    assert header.n_elements == 21 * 17 * 20 * 19  # C x R x N_rx x D


def test_footer_offset_and_bin_properties() -> None:
    frame = CubeFrame(
        cube=np.zeros((1, 1, 2, 2, 2), np.int16), frame_counter=1, sensor_time=0, time_ns=0
    )
    footer = encode_frame_datagrams(frame)[-1][18:]
    assert read(footer, 4, "1") == 3 and read(footer, 8, "4") == 63  # flags, port id
    speed, rng, bins = struct.unpack_from(">fff", footer, 32)
    assert (round(speed, 4), round(rng, 4), round(bins, 4)) == (0.1, 0.33, 10.0)


def test_numbers_of_the_page() -> None:
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    cube = np.zeros((2, 8, 200, 128, 2), np.int16)
    frame = CubeFrame(cube=cube, frame_counter=0, sensor_time=0, time_ns=0)
    datagrams = encode_frame_datagrams(frame)
    volume = 4 * 2 * 8 * 200 * 128
    total = sum(len(d) for d in datagrams)
    assert (volume, len(datagrams), total) == (1_638_400, 1_146, 1_668_296)
    assert 18 * len(datagrams) == 20_628 and round(18 * total * 8 / 1e6) == 240
    for number in ("1,638,400", "1,146", "1,668,296", "20,628", "240 Mbit/s", "0x29B1"):
        assert number in DOC
    assert "256 MiB" in DOC and MAX_CUBE_BYTES == 256 * 2**20


def test_capture_timestamps_count_microseconds() -> None:
    reader = open_log(real_file(UMRR_CAPTURE))
    sensor, received = [], []
    for batch in reader.datagram_batches(["udp:55555"]):
        for i in range(len(batch)):
            datagram = batch.data[batch.offsets[i] : batch.offsets[i + 1]].tobytes()
            h = parse_sms_header(datagram)
            assert (h.header_length, h.flags, h.app_protocol) == (18, 0x0D, 8)
            port = parse_port_header(datagram, h.header_length)
            assert port.port_id == 66
            sensor.append(port.timestamp)
            received.append(int(batch.time_ns[i]))
    steps = np.diff(np.array(sensor, np.int64))
    assert len(sensor) == 2047 and int(np.median(steps)) == 55_000  # 55 ms in microseconds
    span_s = (received[-1] - received[0]) / 1e9
    assert abs((sensor[-1] - sensor[0]) / 1e6 - span_s) < 0.01 * span_s
    assert "55,000 per 55 ms frame" in DOC
    assert re.search(r"port ids? 5 \(cube\) and 63", DOC)
