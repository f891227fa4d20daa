"""pcap / pcapng readers against plain-Python references and hand-built files."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from support.captures import (
    Section,
    build_pcap,
    build_pcapng,
    ref_pcap_records,
    ref_udp,
    sms_datagram,
    udp_frame,
)

from rdbev_data.errors import SourceError, UnsupportedFormatError
from rdbev_data.records import StreamKind
from rdbev_data.sources import (
    PcapngReader,
    PcapReader,
    TruncatedLogError,
    open_log,
)
from rdbev_data.sources._kinds import kind_of_udp
from rdbev_data.sources._pcap import walk_pcap_records
from rdbev_data.sources._udp import SKIP_REASONS, udp_payloads


def _mixed_frames() -> list[tuple[int, bytes]]:
    """Datagrams on two ports plus one frame of every kind that must be skipped."""
    frames = [(1_000 + 10 * i, udp_frame(sms_datagram(40 + i, i), 55555)) for i in range(6)]
    frames += [
        (2_000, udp_frame(b"other", 5353)),
        (2_010, udp_frame(b"vlan", 55555, vlans=1)),
        (2_020, udp_frame(b"qinq", 55555, vlans=2)),
        (2_030, udp_frame(b"tcp", 80, proto=6)),
        (2_040, udp_frame(b"v6", 1, ethertype=0x86DD)),
        (2_050, udp_frame(b"frag", 55555, frag=0x2000)),
        (2_060, udp_frame(b"frag2", 55555, frag=0x0010)),
        (2_070, udp_frame(b"opts", 55555, ihl_words=6)),
        (2_080, udp_frame(b"cut", 55555)[:-2]),
        (2_090, b"\x02" * 10),
        (2_100, udp_frame(b"", 55555)),
    ]
    return frames


def _payloads(reader) -> list[tuple[str, int, bytes]]:
    return [(m.stream, m.time_ns, bytes(m.payload)) for m in reader.messages()]


def _reference(data: bytes, linktype: int = 1) -> tuple[list[tuple[str, int, bytes]], dict]:
    records, _ = ref_pcap_records(data)
    out, skipped = [], {}
    for time_ns, off, n in records:
        status, port, payload = ref_udp(data[off : off + n], linktype)
        if status == "ok":
            out.append((f"udp:{port}", time_ns, payload))
        else:
            skipped[status] = skipped.get(status, 0) + 1
    return out, skipped


@pytest.mark.parametrize("big", [False, True])
@pytest.mark.parametrize("nanos", [False, True])
def test_pcap_matches_reference(tmp_path: Path, big: bool, nanos: bool) -> None:
    frames = [(t * 1000 if not nanos else t, f) for t, f in _mixed_frames()]
    data = build_pcap(frames, big=big, nanos=nanos)
    path = tmp_path / "x.pcap"
    path.write_bytes(data)
    reader = open_log(path)
    assert isinstance(reader, PcapReader) and reader.format == "pcap"
    expected, skipped = _reference(data)
    assert _payloads(reader) == expected
    assert reader.skipped == skipped
    assert set(skipped) == {"non_udp", "non_ipv4", "ip_fragment", "snapped", "malformed"}
    streams = {s.name: s for s in reader.streams()}
    assert streams["udp:55555"].count == sum(1 for e in expected if e[0] == "udp:55555")
    assert streams["udp:55555"].kind is StreamKind.RADAR_DATAGRAMS
    assert streams["udp:5353"].kind is StreamKind.OTHER
    assert streams["udp:5353"].start_ns == streams["udp:5353"].end_ns == expected[6][1]
    assert reader.truncated_at is None and reader.warnings == []


def test_walk_kernel_matches_reference_records() -> None:
    data = build_pcap(_mixed_frames())
    buf = np.frombuffer(data, np.uint8)
    out = [np.empty(64, np.int64) for _ in range(3)]
    n, pos, status, _ = walk_pcap_records(buf, 24, len(data), False, True, 262144, *out)
    records, _ = ref_pcap_records(data)
    assert (n, pos, status) == (len(records), len(data), 0)
    assert [(int(out[2][i]), int(out[0][i]), int(out[1][i])) for i in range(n)] == records


@pytest.mark.parametrize(
    ("linktype", "link"), [(101, "raw"), (228, "raw"), (113, "sll"), (1, "ethernet")]
)
def test_udp_kernel_per_linktype(linktype: int, link: str) -> None:
    frames = [udp_frame(b"abc", 7, link=link), udp_frame(b"de", 8, link=link, proto=1)]
    if link == "sll":
        frames.append(udp_frame(b"x", 9, link=link, ethertype=0x86DD))
    blob = b"".join(frames)
    off = np.cumsum([0] + [len(f) for f in frames[:-1]]).astype(np.int64)
    lens = np.array([len(f) for f in frames], np.int64)
    pay_off, pay_len, port, status = udp_payloads(
        np.frombuffer(blob, np.uint8),
        off,
        lens,
        np.full(len(frames), linktype, np.int32),
        np.zeros(len(frames), np.uint8),
    )
    for i, f in enumerate(frames):
        name, ref_port, ref_payload = ref_udp(f, linktype)
        assert SKIP_REASONS[status[i]] == name
        if name == "ok":
            assert port[i] == ref_port
            assert blob[pay_off[i] : pay_off[i] + pay_len[i]] == ref_payload


def test_unsupported_linktype_is_counted(tmp_path: Path) -> None:
    path = tmp_path / "x.pcap"
    path.write_bytes(build_pcap([(1, b"\0" * 40), (2, b"\0" * 40)], linktype=147))
    reader = open_log(path)
    assert reader.streams() == []
    assert reader.skipped == {"unsupported_linktype": 2}


@pytest.mark.parametrize("max_datagrams", [1, 2, 5, 8192])
def test_pcap_batches_equal_messages(tmp_path: Path, max_datagrams: int) -> None:
    path = tmp_path / "x.pcap"
    path.write_bytes(build_pcap(_mixed_frames()))
    reader = open_log(path)
    plain = [m for m in _payloads(reader) if m[0] == "udp:55555"]
    batches = list(reader.datagram_batches(["udp:55555"], max_datagrams))
    got = []
    for b in batches:
        assert len(b) <= max_datagrams and b.stream == "udp:55555"
        assert b.data.dtype == np.uint8 and b.offsets.dtype == np.int64
        assert b.header_stamp_ns is None and (b.udp_port == 55555).all()
        got += [
            (b.stream, int(b.time_ns[i]), b.data[b.offsets[i] : b.offsets[i + 1]].tobytes())
            for i in range(len(b))
        ]
    assert got == plain


def test_pcap_batches_two_ports_ordered_by_time(tmp_path: Path) -> None:
    frames = [(t, udp_frame(b"p%d" % t, 1 + t % 2)) for t in range(20)]
    path = tmp_path / "x.pcap"
    path.write_bytes(build_pcap(frames))
    batches = list(open_log(path).datagram_batches(["udp:1", "udp:2"], 4))
    firsts = [int(b.time_ns[0]) for b in batches]
    assert firsts == sorted(firsts)
    assert sum(len(b) for b in batches) == 20


def test_pcap_truncated_at_every_offset(tmp_path: Path) -> None:
    data = build_pcap(_mixed_frames()[:5])
    path = tmp_path / "cut.pcap"
    full, _ = _reference(data)
    for cut in range(24, len(data)):
        path.write_bytes(data[:cut])
        reader = open_log(path)
        records, stop = ref_pcap_records(data[:cut])
        expected, _ = _reference(data[:cut])
        assert _payloads(reader) == expected == full[: len(expected)]
        assert reader.truncated_at == stop
        if stop is not None:
            assert "cut short" in reader.warnings[0] and f"byte {stop}" in reader.warnings[0]
            with pytest.raises(TruncatedLogError, match=f"byte {stop}"):
                list(open_log(path, strict=True).messages())


def test_pcap_corrupt_record_header(tmp_path: Path) -> None:
    data = bytearray(build_pcap(_mixed_frames()[:3]))
    second = 24 + 16 + struct.unpack("<I", data[24 + 8 : 24 + 12])[0]
    data[second + 8 : second + 12] = struct.pack("<I", 0x7FFFFFFF)
    path = tmp_path / "bad.pcap"
    path.write_bytes(bytes(data))
    reader = open_log(path)
    assert len(_payloads(reader)) == 1
    assert reader.truncated_at == second
    assert "impossible length" in reader.warnings[0]


def test_pcap_header_errors(tmp_path: Path) -> None:
    path = tmp_path / "x.pcap"
    path.write_bytes(build_pcap([])[:10])
    with pytest.raises(SourceError, match=r"global header cut short at byte 10"):
        PcapReader(path)
    path.write_bytes(b"")
    with pytest.raises(SourceError, match="empty"):
        PcapReader(path)
    path.write_bytes(b"\x01\x02\x03\x04" * 10)
    with pytest.raises(UnsupportedFormatError, match=r"not a pcap file \(starts with '01020304'"):
        PcapReader(path)
    path.write_bytes(build_pcap([]))
    reader = open_log(path)
    assert reader.streams() == [] and list(reader.messages()) == []


def test_unknown_stream_name(tmp_path: Path) -> None:
    path = tmp_path / "x.pcap"
    path.write_bytes(build_pcap(_mixed_frames()))
    reader = open_log(path)
    with pytest.raises(SourceError, match=r"no stream 'udp:1'"):
        list(reader.messages(["udp:1"]))
    with pytest.raises(ValueError, match="max_datagrams must be a positive int"):
        list(reader.datagram_batches(["udp:55555"], 0))


def test_udp_stream_kind_from_content() -> None:
    good = sms_datagram(40, 3)
    assert kind_of_udp([good, sms_datagram(41, 4)]) == StreamKind.RADAR_DATAGRAMS
    bad_crc = good[:1] + b"\x02" + good[2:]  # header CRC no longer matches
    for bad in (bad_crc, b"\x7f" + good[1:], good[:2] + b"\x05" + good[3:], good[:10]):
        assert kind_of_udp([good, bad]) == StreamKind.OTHER
    assert kind_of_udp([]) == StreamKind.OTHER


# -- pcapng ----------------------------------------------------------------------------


def _pcapng_sections() -> list[Section]:
    eth = Section(
        big=False,
        interfaces=[(1, None, 0), (1, 9, 0), (1, 0x80 | 20, 10)],
        blocks=[
            ("epb", 0, 1_000_000, udp_frame(b"us", 1)),
            ("epb", 1, 2_000_000_123, udp_frame(sms_datagram(), 55555, vlans=1)),
            ("spb", udp_frame(b"simple", 3)),
            ("nrb",),
            ("epb", 2, (3 << 20) | (1 << 19), udp_frame(b"bin", 4)),
            ("opb", 0, 4_000_000, udp_frame(b"old", 5)),
            ("epb", 9, 5, udp_frame(b"nobody", 6)),
            ("epb", 0, 4_000_001, udp_frame(b"tcp", 6, proto=6)),
        ],
    )
    raw_be = Section(
        big=True,
        interfaces=[(101, 6, 0)],
        blocks=[("epb", 0, 5_000_000, udp_frame(b"be", 7, link="raw"))],
    )
    return [eth, raw_be]


PCAPNG_EXPECTED = [
    ("udp:1", 1_000_000_000, b"us"),
    ("udp:55555", 2_000_000_123, sms_datagram()),
    ("udp:3", 2_000_000_123, b"simple"),
    ("udp:4", 13_500_000_000, b"bin"),
    ("udp:5", 4_000_000_000, b"old"),
    ("udp:7", 5_000_000_000, b"be"),
]


def test_pcapng_blocks_interfaces_resolutions(tmp_path: Path) -> None:
    path = tmp_path / "x.pcapng"
    path.write_bytes(build_pcapng(_pcapng_sections()))
    reader = open_log(path)
    assert isinstance(reader, PcapngReader) and reader.format == "pcapng"
    assert _payloads(reader) == PCAPNG_EXPECTED
    assert reader.skipped == {"bad_interface": 1, "non_udp": 1}
    assert "1 simple packet blocks carry no timestamp" in reader.warnings[0]
    kinds = {s.name: s.kind for s in reader.streams()}
    assert kinds["udp:55555"] is StreamKind.RADAR_DATAGRAMS and kinds["udp:1"] is StreamKind.OTHER
    batch = next(iter(reader.datagram_batches(["udp:55555"])))
    assert batch.data.tobytes() == sms_datagram() and batch.time_ns.tolist() == [2_000_000_123]


def test_pcapng_truncated_at_every_offset(tmp_path: Path) -> None:
    data = build_pcapng(_pcapng_sections())
    path = tmp_path / "cut.pcapng"
    # block boundaries, from the file itself
    bounds, pos, order = [], 0, "<"
    while pos < len(data):
        if data[pos : pos + 4] == b"\x0a\x0d\x0d\x0a":
            order = ">" if data[pos + 8 : pos + 12] == b"\x1a\x2b\x3c\x4d" else "<"
        pos += struct.unpack(order + "I", data[pos + 4 : pos + 8])[0]
        bounds.append(pos)
    for cut in [*range(12, 200), *range(200, len(data), 3)]:  # every alignment
        path.write_bytes(data[:cut])
        reader = open_log(path)
        got = _payloads(reader)
        assert got == PCAPNG_EXPECTED[: len(got)]
        complete = max([b for b in bounds if b <= cut], default=0)
        assert reader.truncated_at == (None if cut in bounds else complete)


def test_pcapng_header_errors(tmp_path: Path) -> None:
    path = tmp_path / "x.pcapng"
    path.write_bytes(build_pcapng(_pcapng_sections())[:8])
    with pytest.raises(SourceError, match="section header cut short at byte 8"):
        PcapngReader(path)
    path.write_bytes(b"\x0a\x0d\x0d\x0a" + b"\x1c\0\0\0" + b"\0" * 20)
    reader = PcapngReader(path)
    assert list(reader.messages()) == []
    assert "without a byte-order magic" in reader.warnings[0]
    path.write_bytes(build_pcap([]))
    with pytest.raises(UnsupportedFormatError, match="not a pcapng file"):
        PcapngReader(path)
