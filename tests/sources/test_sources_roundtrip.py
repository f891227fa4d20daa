"""Writer -> reader round trips over every log format, batches against the plain path."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from support.captures import sms_datagram

from rdbev_data.errors import SourceError
from rdbev_data.records import StreamKind
from rdbev_data.sources import (
    LogWriteError,
    LogWriter,
    deserialize,
    encode_packet_cdr,
    encode_packets_cdr,
    get_typestore,
    open_log,
)

FORMATS = {
    "mcap-zstd": ("mcap", {"compression": "zstd"}, "log.mcap"),
    "mcap-lz4": ("mcap", {"compression": "lz4"}, "log.mcap"),
    "mcap-none": ("mcap", {"compression": "none"}, "log.mcap"),
    "rosbag2-sqlite3": ("rosbag2", {"storage": "sqlite3"}, "bag"),
    "rosbag2-mcap": ("rosbag2", {"storage": "mcap"}, "bag"),
    "rosbag1": ("rosbag1", {}, "log.bag"),
}
READ_FORMAT = {"mcap": "mcap", "rosbag2": "rosbag2", "rosbag1": "rosbag1"}


def _cloud_cdr(stamp_ns: int, n: int) -> bytes:
    store = get_typestore()
    T = store.types
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id="lidar",
    )
    fields = [
        T["sensor_msgs/msg/PointField"](name=c, offset=4 * k, datatype=7, count=1)
        for k, c in enumerate("xyz")
    ]
    msg = T["sensor_msgs/msg/PointCloud2"](
        header=header,
        height=1,
        width=n,
        fields=fields,
        is_bigendian=False,
        point_step=12,
        row_step=12 * n,
        data=np.arange(12 * n, dtype=np.uint8),
        is_dense=True,
    )
    return bytes(store.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2"))


def _image_cdr(stamp_ns: int, data: bytes) -> bytes:
    store = get_typestore()
    T = store.types
    msg = T["sensor_msgs/msg/CompressedImage"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
            frame_id="cam",
        ),
        format="raw",
        data=np.frombuffer(data, np.uint8),
    )
    return bytes(store.serialize_cdr(msg, "sensor_msgs/msg/CompressedImage"))


STREAMS = {
    "/radar/packet": "ethernet_msgs/msg/Packet",
    "/radar/packets": "ethernet_msgs/msg/Packets",
    "/lidar/points": "sensor_msgs/msg/PointCloud2",
    "/camera": "sensor_msgs/msg/CompressedImage",
}


def _messages() -> list[tuple[str, int, bytes]]:
    """Interleaved messages of all streams, written out of time order in places."""
    out = []
    t0 = 1_700_000_000_000_000_000
    for i in range(40):
        t = t0 + 1_000_000 * i
        out.append(
            (
                "/radar/packet",
                t + 11,
                encode_packet_cdr(
                    sms_datagram(30 + i, i), t, 5000 + i, 55555 + i % 2, frame_id="r" * (i % 5)
                ),
            )
        )
        if i % 4 == 0:
            burst = [sms_datagram(10 + k, k) for k in range(i % 7 + 1)]
            out.append(
                (
                    "/radar/packets",
                    t + 22,
                    encode_packets_cdr(
                        burst, [t + k for k in range(len(burst))], receiver_port=55556
                    ),
                )
            )
        if i % 10 == 3:
            out.append(("/lidar/points", t + 33, _cloud_cdr(t, 5 + i)))
        if i % 8 == 1:
            out.append(("/camera", t + 44, _image_cdr(t, bytes(range(i)))))
    # a few out of order
    out[5], out[9] = out[9], out[5]
    return out


def _write(path: Path, fmt: str, kw: dict, msgs: list[tuple[str, int, bytes]]) -> None:
    with LogWriter(path, fmt, **kw) as w:
        for name, msgtype in STREAMS.items():
            w.add_stream(name, msgtype)
        for name, t, cdr in msgs:
            w.write(name, t, cdr)


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(path.rglob("*")) if path.is_dir() else [path]:
        h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()


def _reference_datagrams(msgs, name, msgtype, payload_field="payload"):
    """(log time, receiver port, header stamp, payload) through the deserializer."""
    out = []
    for _, t, cdr in sorted((m for m in msgs if m[0] == name), key=lambda m: m[1]):
        msg = deserialize(msgtype, cdr)
        packets = msg.packets if msgtype.endswith("Packets") else [msg]
        for p in packets:
            stamp = p.header.stamp.sec * 10**9 + p.header.stamp.nanosec
            port = getattr(p, "receiver_port", -1)
            out.append((t, port, stamp, bytes(getattr(p, payload_field))))
    return out


def _batched(batches) -> list[tuple[int, int, int, bytes]]:
    out = []
    for b in batches:
        for i in range(len(b)):
            out.append(
                (
                    int(b.time_ns[i]),
                    int(b.udp_port[i]),
                    int(b.header_stamp_ns[i]),
                    b.data[b.offsets[i] : b.offsets[i + 1]].tobytes(),
                )
            )
    return out


@pytest.fixture(scope="module", params=sorted(FORMATS))
def written(request, tmp_path_factory):
    fmt, kw, name = FORMATS[request.param]
    msgs = _messages()
    path = tmp_path_factory.mktemp(request.param) / name
    _write(path, fmt, kw, msgs)
    return request.param, path, msgs


def test_roundtrip_messages(written) -> None:
    key, path, msgs = written
    reader = open_log(path)
    assert reader.format == READ_FORMAT[FORMATS[key][0]]
    got = [(m.stream, m.time_ns, bytes(m.payload)) for m in reader.messages()]
    assert got == sorted(msgs, key=lambda m: m[1])
    assert reader.skipped == {} and reader.truncated_at is None


def test_roundtrip_streams(written) -> None:
    _, path, msgs = written
    streams = {s.name: s for s in open_log(path).streams()}
    assert set(streams) == set(STREAMS)
    for name, msgtype in STREAMS.items():
        times = [t for n, t, _ in msgs if n == name]
        s = streams[name]
        assert (s.msgtype, s.count, s.start_ns, s.end_ns) == (
            msgtype,
            len(times),
            min(times),
            max(times),
        )
        assert s.rate_hz == pytest.approx((len(times) - 1) / ((max(times) - min(times)) * 1e-9))
    assert streams["/radar/packet"].kind is StreamKind.RADAR_DATAGRAMS
    assert streams["/radar/packets"].kind is StreamKind.RADAR_DATAGRAMS
    assert streams["/lidar/points"].kind is StreamKind.LIDAR_POINTS
    assert streams["/camera"].kind is StreamKind.OTHER


@pytest.mark.parametrize("max_datagrams", [3, 8192])
def test_roundtrip_batches_equal_deserializer(written, max_datagrams: int) -> None:
    _, path, msgs = written
    reader = open_log(path)
    for name in ("/radar/packet", "/radar/packets"):
        batches = list(reader.datagram_batches([name], max_datagrams))
        assert all(len(b) <= max_datagrams and b.stream == name for b in batches)
        assert _batched(batches) == _reference_datagrams(msgs, name, STREAMS[name])
    both = list(reader.datagram_batches(["/radar/packet", "/radar/packets"], max_datagrams))
    assert sum(len(b) for b in both) == sum(
        len(_reference_datagrams(msgs, n, STREAMS[n])) for n in ("/radar/packet", "/radar/packets")
    )
    firsts = [int(b.time_ns[0]) for b in both]
    assert firsts == sorted(firsts)


def test_roundtrip_generic_payload_field(written) -> None:
    _, path, msgs = written
    reader = open_log(path)
    batches = list(reader.datagram_batches(["/camera"], payload_field="data"))
    assert _batched(batches) == _reference_datagrams(msgs, "/camera", STREAMS["/camera"], "data")
    with pytest.raises(
        SourceError, match=r"has no field 'nope'; pass payload_field= one of \[.*'data'"
    ):
        list(reader.datagram_batches(["/camera"], payload_field="nope"))


def test_writers_are_deterministic(tmp_path: Path) -> None:
    msgs = _messages()
    for key, (fmt, kw, name) in FORMATS.items():
        a, b = tmp_path / f"a-{key}" / name, tmp_path / f"b-{key}" / name
        a.parent.mkdir()
        b.parent.mkdir()
        _write(a, fmt, kw, msgs)
        _write(b, fmt, kw, msgs)
        assert _digest(a) == _digest(b), key


def test_pcap_writer_roundtrip_and_framing(tmp_path: Path) -> None:
    path = tmp_path / "x.pcap"
    datagrams = [(10**18 + 7 * i, 55555 + i % 3, sms_datagram(i, i)) for i in range(30)]
    with LogWriter(path, "pcap") as w:
        for t, port, payload in datagrams:
            w.write_datagram(t, port, payload, sender_port=4242 if port == 55556 else None)
    reader = open_log(path)
    assert [(m.stream, m.time_ns, m.payload) for m in reader.messages()] == [
        (f"udp:{p}", t, d) for t, p, d in datagrams
    ]
    assert reader.skipped == {}
    raw = path.read_bytes()
    frame = raw[24 + 16 : 24 + 16 + 14 + 20 + 8 + len(datagrams[0][2])]
    from support.captures import ipv4_checksum

    assert ipv4_checksum(frame[14:34]) == 0  # a valid header sums to 0xFFFF
    assert int.from_bytes(frame[16:18], "big") == 20 + 8 + len(datagrams[0][2])
    kinds = {s.name: s.kind for s in reader.streams()}
    assert set(kinds.values()) == {StreamKind.RADAR_DATAGRAMS}


@pytest.mark.parametrize("key", ["mcap-zstd", "mcap-lz4", "mcap-none", "rosbag2-mcap"])
def test_mcap_opens_with_the_mcap_library(tmp_path: Path, key: str) -> None:
    """What Foxglove needs: ros2msg schemas that mcap_ros2 can decode with."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    fmt, kw, name = FORMATS[key]
    msgs = _messages()
    path = tmp_path / name
    _write(path, fmt, kw, msgs)
    storage = next(path.glob("*.mcap")) if path.is_dir() else path
    with storage.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        decoded = list(reader.iter_decoded_messages(log_time_order=True))
    assert len(decoded) == len(msgs)
    schema, channel, message, packet = next(d for d in decoded if d[1].topic == "/radar/packet")
    assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
    ref = deserialize("ethernet_msgs/msg/Packet", message.data)
    assert bytes(packet.payload) == bytes(ref.payload) and packet.receiver_port == ref.receiver_port


def test_writer_errors(tmp_path: Path) -> None:
    with pytest.raises(LogWriteError, match=r"log format 'zip' cannot be written"):
        LogWriter(tmp_path / "x", "zip")
    with pytest.raises(LogWriteError, match=r"rosbag2 storage 'csv' is not supported"):
        LogWriter(tmp_path / "x", "rosbag2", storage="csv")
    with pytest.raises(LogWriteError, match=r"MCAP compression 'gz' is not supported"):
        LogWriter(tmp_path / "x", "mcap", compression="gz")
    (tmp_path / "exists.mcap").write_bytes(b"")
    with pytest.raises(LogWriteError, match="exists; pass overwrite=True"):
        LogWriter(tmp_path / "exists.mcap", "mcap")
    (tmp_path / "folder").mkdir()
    with pytest.raises(LogWriteError, match="not a ROS 2 bag; refusing to delete it"):
        LogWriter(tmp_path / "folder", "rosbag2", overwrite=True)
    with LogWriter(tmp_path / "exists.mcap", "mcap", overwrite=True) as w:
        with pytest.raises(LogWriteError, match="not in the typestore"):
            w.add_stream("/a", "nope_msgs/msg/Nope")
        w.add_stream("/a", "ethernet_msgs/msg/Packet")
        with pytest.raises(LogWriteError, match="already added"):
            w.add_stream("/a", "ethernet_msgs/msg/Packet")
        with pytest.raises(LogWriteError, match="stream name must be a non-empty str"):
            w.add_stream("", "ethernet_msgs/msg/Packet")
        with pytest.raises(LogWriteError, match=r"unknown stream '/b'"):
            w.write("/b", 1, b"")
        with pytest.raises(LogWriteError, match="time_ns must be in"):
            w.write("/a", -1, b"")
        with pytest.raises(LogWriteError, match="time_ns must be an int"):
            w.write("/a", 1.5, b"")
        with pytest.raises(LogWriteError, match="write_datagram\\(\\) is for pcap"):
            w.write_datagram(1, 1, b"")
    with pytest.raises(LogWriteError, match="the writer is closed"):
        w.write("/a", 1, b"")
    with LogWriter(tmp_path / "p.pcap", "pcap") as p:
        with pytest.raises(LogWriteError, match="pcap has no named streams"):
            p.add_stream("/a", "ethernet_msgs/msg/Packet")
        with pytest.raises(LogWriteError, match="pcap holds datagrams only"):
            p.write("/a", 1, b"")
        with pytest.raises(LogWriteError, match="udp_port must be an int"):
            p.write_datagram(1, 70000, b"")
        with pytest.raises(LogWriteError, match="exceeds 65507"):
            p.write_datagram(1, 1, bytes(65508))
    with LogWriter(tmp_path / "r.bag", "rosbag1") as r:
        r.add_stream("/a", "ethernet_msgs/msg/Packet")
        with pytest.raises(LogWriteError, match="cannot convert 3 CDR bytes"):
            r.write("/a", 1, b"\x00\x01\x00")
