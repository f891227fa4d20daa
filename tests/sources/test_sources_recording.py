"""Format detection, open_log / open_recording, merging logs recorded together."""

from __future__ import annotations

from pathlib import Path

import pytest
from support.captures import Section, build_pcap, build_pcapng, sms_datagram, udp_frame

from rdbev_data.errors import SourceError, UnsupportedFormatError
from rdbev_data.sources import (
    READERS,
    LogNotFoundError,
    LogReader,
    LogWriter,
    Recording,
    detect_format,
    encode_packet_cdr,
    open_log,
    open_recording,
)


def _pcap(path: Path, times: list[int], port: int = 55555) -> None:
    path.write_bytes(
        build_pcap([(t, udp_frame(sms_datagram(10, k), port)) for k, t in enumerate(times)])
    )


def _mcap(path: Path, times: list[int], topic: str = "/radar") -> None:
    with LogWriter(path, "mcap") as w:
        w.add_stream(topic, "ethernet_msgs/msg/Packet")
        for t in times:
            w.write(topic, t, encode_packet_cdr(b"m%d" % t, t))


def test_detect_by_content_not_extension(tmp_path: Path) -> None:
    _pcap(tmp_path / "capture.pcapng", [1])  # classic pcap named .pcapng, like the real one
    (tmp_path / "real.pcapng").write_bytes(build_pcapng([Section(interfaces=[(1, None, 0)])]))
    _mcap(tmp_path / "log.dat", [1])
    with LogWriter(tmp_path / "old.bag", "rosbag1") as w:
        w.add_stream("/a", "ethernet_msgs/msg/Packet")
    with LogWriter(tmp_path / "bag2", "rosbag2", storage="sqlite3") as w:
        w.add_stream("/a", "ethernet_msgs/msg/Packet")
    assert detect_format(tmp_path / "capture.pcapng") == "pcap"
    assert detect_format(tmp_path / "real.pcapng") == "pcapng"
    assert detect_format(tmp_path / "log.dat") == "mcap"
    assert detect_format(tmp_path / "old.bag") == "rosbag1"
    assert detect_format(tmp_path / "bag2") == "rosbag2"
    assert detect_format(next((tmp_path / "bag2").glob("*.db3"))) == "rosbag2"
    for name in ("capture.pcapng", "real.pcapng", "log.dat", "old.bag", "bag2"):
        reader = open_log(tmp_path / name)
        assert isinstance(reader, LogReader) and isinstance(reader, READERS[reader.format])
        assert reader.size_bytes > 0


def test_bad_inputs_give_one_clear_line(tmp_path: Path) -> None:
    with pytest.raises(LogNotFoundError, match=r"no such file or folder; check the path"):
        open_log(tmp_path / "missing.pcap")
    with pytest.raises(FileNotFoundError):
        open_recording([tmp_path / "missing"])
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(SourceError, match=r"empty.mcap': the file is empty"):
        open_log(tmp_path / "empty.mcap")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(
        UnsupportedFormatError,
        match=r"unknown log format \(starts with '68656c6c6f'.*supported formats are",
    ):
        open_log(tmp_path / "notes.txt")
    (tmp_path / "broken.pcap").write_bytes(b"garbage!" * 4)
    with pytest.raises(
        UnsupportedFormatError, match="the extension says 'pcap' but the content does not match"
    ):
        open_log(tmp_path / "broken.pcap")
    (tmp_path / "dir").mkdir()
    with pytest.raises(
        UnsupportedFormatError, match="use open_recording|open it with open_recording"
    ):
        open_log(tmp_path / "dir")
    with pytest.raises(SourceError, match="the folder holds no log file"):
        open_recording([tmp_path / "dir"])
    with pytest.raises(SourceError, match="needs at least one path"):
        open_recording([])


def test_folder_of_logs_merged_by_time(tmp_path: Path) -> None:
    drive = tmp_path / "drive"
    drive.mkdir()
    _pcap(drive / "radar.pcap", [10, 30, 50, 70])
    _mcap(drive / "lidar.mcap", [20, 40, 60], topic="/lidar_packets")
    (drive / "README.txt").write_text("notes")
    (drive / ".hidden").write_text("x")
    (drive / "empty.pcap").write_bytes(b"")
    rec = open_recording(drive)
    assert isinstance(rec, Recording)
    assert {s.name for s in rec.streams()} == {"udp:55555", "/lidar_packets"}
    assert [(m.stream, m.time_ns) for m in rec.messages()] == [
        ("udp:55555", 10),
        ("/lidar_packets", 20),
        ("udp:55555", 30),
        ("/lidar_packets", 40),
        ("udp:55555", 50),
        ("/lidar_packets", 60),
        ("udp:55555", 70),
    ]
    assert len(rec.ignored) == 3 and any("README.txt: not a log" in i for i in rec.ignored)
    assert any("empty.pcap" in i and "empty" in i for i in rec.ignored)
    report = rec.report()
    assert [s["format"] for s in report["sources"]] == ["mcap", "pcap"]
    batches = list(rec.datagram_batches(["udp:55555", "/lidar_packets"], 2))
    assert [int(b.time_ns[0]) for b in batches] == sorted(int(b.time_ns[0]) for b in batches)
    assert sum(len(b) for b in batches) == 7
    with pytest.raises(SourceError, match=r"no stream '/nope' in the recording"):
        list(rec.messages(["/nope"]))


def test_clashing_stream_names_are_prefixed(tmp_path: Path) -> None:
    _pcap(tmp_path / "front.pcap", [1, 3])
    _pcap(tmp_path / "rear.pcap", [2, 4])
    _pcap(tmp_path / "other.pcap", [5], port=6000)
    with open_recording(
        [tmp_path / "front.pcap", tmp_path / "rear.pcap", tmp_path / "other.pcap"]
    ) as rec:
        names = [s.name for s in rec.streams()]
        assert names == ["front.pcap:udp:55555", "rear.pcap:udp:55555", "udp:6000"]
        got = [
            (m.stream, m.time_ns)
            for m in rec.messages(["rear.pcap:udp:55555", "front.pcap:udp:55555"])
        ]
        assert got == [
            ("front.pcap:udp:55555", 1),
            ("rear.pcap:udp:55555", 2),
            ("front.pcap:udp:55555", 3),
            ("rear.pcap:udp:55555", 4),
        ]
        batches = list(rec.datagram_batches(["rear.pcap:udp:55555"]))
        assert [b.stream for b in batches] == ["rear.pcap:udp:55555"]


def test_rosbag2_folder_is_one_log(tmp_path: Path) -> None:
    with LogWriter(tmp_path / "bag", "rosbag2") as w:
        w.add_stream("/a", "ethernet_msgs/msg/Packet")
        w.write("/a", 5, encode_packet_cdr(b"x", 5))
    rec = open_recording([tmp_path / "bag"])
    assert [s.format for s in rec.sources] == ["rosbag2"]
    outer = tmp_path / "outer"
    outer.mkdir()
    (tmp_path / "bag").rename(outer / "bag")
    (outer / "junk").mkdir()
    rec = open_recording(outer)
    assert [s.format for s in rec.sources] == ["rosbag2"]
    assert any("junk: folder without metadata.yaml" in i for i in rec.ignored)
