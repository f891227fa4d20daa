"""The real UMRR-96 capture: every transport and port header must parse."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from support.real_data import UMRR_CAPTURE, real_file

from rdbev_data.radar import (
    CubeAssembler,
    looks_like_sms,
    make_datagram_batch,
    parse_sms_header,
    scan_headers,
)


def udp_payloads(path: Path) -> tuple[list[bytes], list[int], list[int]]:
    """(payloads, time_ns, destination ports) of a classic little-endian pcap of
    Ethernet/IPv4/UDP frames: 24-byte global header, 16-byte record headers."""
    data = path.read_bytes()
    assert data[:4] == b"\xd4\xc3\xb2\xa1", "not a little-endian classic pcap"
    payloads, times, ports = [], [], []
    pos = 24
    while pos + 16 <= len(data):
        sec, usec, incl, _orig = struct.unpack_from("<IIII", data, pos)
        frame = data[pos + 16 : pos + 16 + incl]
        pos += 16 + incl
        if struct.unpack_from(">H", frame, 12)[0] != 0x0800 or frame[23] != 17:
            continue  # not IPv4/UDP
        ip = 14 + (frame[14] & 0x0F) * 4
        _src, dst, udp_len, _sum = struct.unpack_from(">HHHH", frame, ip)
        payloads.append(frame[ip + 8 : ip + udp_len])
        times.append(sec * 10**9 + usec * 1000)
        ports.append(dst)
    return payloads, times, ports


@pytest.fixture(scope="module")
def capture():
    return udp_payloads(real_file(UMRR_CAPTURE))


def test_capture_counts(capture):
    payloads, times, ports = capture
    assert len(payloads) == 2048
    batch = make_datagram_batch(payloads, np.array(times), np.array(ports), stream="pcap")
    assembler = CubeAssembler()
    assert assembler.feed(batch) == [] and assembler.flush() == []
    stats = assembler.stats
    radar = stats.port(55555)
    assert radar.datagrams == radar.valid_datagrams == 2047
    assert radar.bad_datagrams == 0 and radar.crc_errors == 0
    assert radar.app_protocols == {8: 2047} and radar.port_ids == {66: 2047}
    assert radar.frames_complete == radar.frames_incomplete == 0
    others = {p: s for p, s in stats.ports.items() if p != 55555}
    assert len(others) == 1
    (other,) = others.values()
    assert (
        other.datagrams == 1 and other.bad_by_reason["start_byte"] == 1 and other.bad_datagrams == 1
    )
    assert stats.datagrams == 2048 and stats.bad_datagrams == 1
    assert scan_headers([batch]).to_dict() == stats.to_dict()


def test_capture_headers_one_by_one(capture):
    payloads, _, ports = capture
    sms = [p for p, port in zip(payloads, ports, strict=True) if port == 55555]
    assert all(looks_like_sms(p) for p in sms)
    assert not any(
        looks_like_sms(p) for p, port in zip(payloads, ports, strict=True) if port != 55555
    )
    heads = {
        (h.header_length, h.flags, h.app_protocol, h.version) for h in map(parse_sms_header, sms)
    }
    assert heads == {(18, 0x0D, 8, 1)}
