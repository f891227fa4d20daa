"""ROS bags: truncation behaviour, old rosbag2 metadata, and the real recordings."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from support.captures import sms_datagram
from support.real_data import UMRR_CAPTURE, VLS128_BAG, real_file

from rdbev_data.errors import SourceError
from rdbev_data.records import StreamKind
from rdbev_data.sources import (
    LogWriter,
    Rosbag2Reader,
    deserialize,
    encode_packet_cdr,
    open_log,
)

PACKET = "ethernet_msgs/msg/Packet"


def _write(path: Path, fmt: str, n: int = 200, **kw) -> list[tuple[int, bytes]]:
    msgs = [(1000 * (i + 1), encode_packet_cdr(sms_datagram(200, i), i)) for i in range(n)]
    with LogWriter(path, fmt, **kw) as w:
        w.add_stream("/radar", PACKET)
        for t, cdr in msgs:
            w.write("/radar", t, cdr)
    return msgs


def _read_or_error(path: Path) -> tuple[list[tuple[int, bytes]], str | None]:
    """Messages read before an error, and that error's message: never another exception."""
    got: list[tuple[int, bytes]] = []
    try:
        reader = open_log(path)
        for m in reader.messages():
            got.append((m.time_ns, bytes(m.payload)))
    except SourceError as exc:
        return got, str(exc)
    return got, None


def test_rosbag1_truncated_gives_one_clear_error(tmp_path: Path) -> None:
    full = tmp_path / "full.bag"
    msgs = _write(full, "rosbag1")
    data = full.read_bytes()
    cut = tmp_path / "cut.bag"
    for at in range(13, len(data), max(1, len(data) // 40)):
        cut.write_bytes(data[:at])
        got, error = _read_or_error(cut)
        assert got == msgs[: len(got)]
        assert error is not None and str(cut) in error
        assert "rosbag reindex" in error or "damaged" in error


def test_rosbag2_sqlite_truncated_gives_clear_error_or_prefix(tmp_path: Path) -> None:
    full = tmp_path / "full"
    msgs = _write(full, "rosbag2", storage="sqlite3")
    db = next(full.glob("*.db3"))
    data = db.read_bytes()
    errors = 0
    for at in range(100, len(data), max(1, len(data) // 25)):
        bag = tmp_path / f"cut{at}"
        shutil.copytree(full, bag)
        (bag / db.name).write_bytes(data[:at])
        got, error = _read_or_error(bag)
        assert got == msgs[: len(got)]
        assert error is None or (str(bag) in error and "re-copy it" in error)
        errors += error is not None
    assert errors > 20  # sqlite refuses a cut database: no partial recovery there


def test_rosbag2_mcap_truncated_keeps_messages_before_the_cut(tmp_path: Path) -> None:
    full = tmp_path / "full"
    msgs = _write(full, "rosbag2", n=2000, storage="mcap")
    storage = next(full.glob("*.mcap"))
    data = storage.read_bytes()
    bag = tmp_path / "cut"
    shutil.copytree(full, bag)
    (bag / storage.name).write_bytes(data[: len(data) * 2 // 3])
    reader = open_log(bag)
    assert isinstance(reader, Rosbag2Reader)
    got = [(m.time_ns, bytes(m.payload)) for m in reader.messages()]
    assert 0 < len(got) < len(msgs) and got == msgs[: len(got)]
    assert reader.truncated_at is not None
    assert any("rosbags cannot read it" in w for w in reader.warnings)
    assert reader.streams()[0].count == len(got)
    assert sum(len(b) for b in reader.datagram_batches(["/radar"])) == len(got)


def test_not_a_bag_folder_and_bad_db3(tmp_path: Path) -> None:
    (tmp_path / "x.db3").write_bytes(b"not sqlite at all")
    with pytest.raises(SourceError, match="not a ROS 2 sqlite3 bag"):
        Rosbag2Reader(tmp_path / "x.db3")
    (tmp_path / "folder").mkdir()
    with pytest.raises(SourceError, match="without metadata.yaml is not a ROS 2 bag"):
        Rosbag2Reader(tmp_path / "folder")
    (tmp_path / "folder" / "metadata.yaml").write_text(
        "rosbag2_bagfile_information: {version: 99}\n"
    )
    with pytest.raises(SourceError, match="rosbags cannot read this ROS 2 bag"):
        open_log(tmp_path / "folder")


# -- real recordings ---------------------------------------------------------------------


@pytest.mark.parametrize("folder", [False, True])
def test_real_vls128_bag(folder: bool) -> None:
    bag = real_file(VLS128_BAG)
    reader = open_log(bag.parent if folder else bag)
    assert reader.format == "rosbag2"
    (s,) = reader.streams()
    assert (s.name, s.msgtype, s.kind, s.count) == (
        "/velodyne_packets",
        "velodyne_msgs/msg/VelodyneScan",
        StreamKind.LIDAR_PACKETS,
        4,
    )
    assert (s.start_ns, s.end_ns) == (1585897255313147068, 1585897255576312065)
    msgs = list(reader.messages())
    assert [len(deserialize(s.msgtype, m.payload).packets) for m in msgs] == [383, 603, 603, 604]
    assert msgs[1].time_ns == 1585897255376374245
    scan = deserialize(s.msgtype, msgs[1].payload)
    assert (
        scan.packets[0].data.shape == (1206,) and scan.packets[0].data[1205] == 0xA1
    )  # model byte: VLS-128


def test_real_umrr_capture() -> None:
    reader = open_log(real_file(UMRR_CAPTURE))
    assert reader.format == "pcap"  # classic pcap despite the name
    streams = {s.name: s for s in reader.streams()}
    assert set(streams) == {"udp:55555", "udp:5353"}  # the extra datagram is mDNS
    radar = streams["udp:55555"]
    assert (radar.count, radar.kind) == (2047, StreamKind.RADAR_DATAGRAMS)
    assert (streams["udp:5353"].count, streams["udp:5353"].kind) == (1, StreamKind.OTHER)
    assert reader.skipped == {} and reader.truncated_at is None
    batches = list(reader.datagram_batches(["udp:55555"], 512))
    assert sum(len(b) for b in batches) == 2047
    first = batches[0].data[: batches[0].offsets[1]].tobytes()
    assert first[0] == 0x7E and first[2] == 18 and first[5] == 8  # header length, port data
    assert batches[0].time_ns[0] == radar.start_ns
