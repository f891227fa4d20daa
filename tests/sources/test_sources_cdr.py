"""Packet CDR by offset against the rosbags serializer/deserializer; the typestore."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rdbev_data.errors import DecodeError
from rdbev_data.sources import (
    MSG_DEFINITIONS,
    deserialize,
    encode_packet_cdr,
    encode_packets_cdr,
    get_ros1_typestore,
    get_typestore,
    message_definition,
    parse_packet_messages,
    register_definition,
)

PACKET, PACKETS = "ethernet_msgs/msg/Packet", "ethernet_msgs/msg/Packets"

payloads = st.binary(min_size=0, max_size=64)
frame_ids = st.text(alphabet="abcxyz/_", max_size=9)
stamps = st.integers(min_value=0, max_value=2**31 * 10**9 - 1)
ports = st.integers(min_value=0, max_value=65535)


def _parse(blobs: list[bytes], burst: bool, ros1: bool = False):
    buf = np.frombuffer(b"".join(blobs), np.uint8)
    lens = np.array([len(b) for b in blobs], np.int64)
    off = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
    pay_off, pay_len, port, stamp, index, ok = parse_packet_messages(buf, off, lens, burst, ros1)
    data = buf.tobytes()
    return [
        (int(i), int(p), int(s), data[a : a + n])
        for a, n, p, s, i in zip(pay_off, pay_len, port, stamp, index, strict=True)
    ], ok


def _reference(blobs: list[bytes], msgtype: str):
    out = []
    for i, blob in enumerate(blobs):
        msg = deserialize(msgtype, blob)
        for p in msg.packets if msgtype == PACKETS else [msg]:
            out.append(
                (
                    i,
                    p.receiver_port,
                    p.header.stamp.sec * 10**9 + p.header.stamp.nanosec,
                    bytes(p.payload),
                )
            )
    return out


@settings(max_examples=60, deadline=None)
@given(payloads, stamps, ports, ports, frame_ids)
def test_encode_packet_equals_rosbags_serializer(payload, stamp, sport, rport, frame_id) -> None:
    cdr = encode_packet_cdr(payload, stamp, sport, rport, frame_id, sender_ip=(1, 2, 3, 4))
    store = get_typestore()
    msg = deserialize(PACKET, cdr)
    assert bytes(store.serialize_cdr(msg, PACKET)) == cdr
    assert (msg.sender_port, msg.receiver_port, msg.header.frame_id) == (sport, rport, frame_id)
    assert list(msg.sender_ip) == [1, 2, 3, 4] and bytes(msg.payload) == payload


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(payloads, stamps), max_size=6), ports, frame_ids)
def test_encode_packets_equals_rosbags_serializer(items, rport, frame_id) -> None:
    cdr = encode_packets_cdr(
        [p for p, _ in items], [s for _, s in items], receiver_port=rport, frame_id=frame_id
    )
    msg = deserialize(PACKETS, cdr)
    assert bytes(get_typestore().serialize_cdr(msg, PACKETS)) == cdr
    assert [bytes(p.payload) for p in msg.packets] == [p for p, _ in items]


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(payloads, stamps, ports, frame_ids), min_size=1, max_size=8), st.booleans()
)
def test_parse_by_offset_equals_deserializer(items, little_endian) -> None:
    store = get_typestore()
    singles = [encode_packet_cdr(p, s, 1, port, f) for p, s, port, f in items]
    if not little_endian:
        singles = [
            bytes(store.serialize_cdr(deserialize(PACKET, c), PACKET, little_endian=False))
            for c in singles
        ]
    got, ok = _parse(singles, burst=False)
    assert ok.all() and got == _reference(singles, PACKET)
    bursts = [
        encode_packets_cdr(
            [p for p, *_ in items[:k]], [s for _, s, *_ in items[:k]], frame_id=items[0][3]
        )
        for k in range(len(items) + 1)
    ]
    got, ok = _parse(bursts, burst=True)
    assert ok.all() and got == _reference(bursts, PACKETS)
    ros1 = [bytes(store.cdr_to_ros1(b, PACKETS)) for b in bursts]
    got, ok = _parse(ros1, burst=True, ros1=True)
    assert ok.all() and got == _reference(bursts, PACKETS)


def test_malformed_messages_are_flagged_not_returned() -> None:
    good = encode_packet_cdr(b"hello", 5)
    blobs = [good, good[:-1], b"\x00\x01", b"\x00\x03\x00\x00" + good[4:], good]
    got, ok = _parse(blobs, burst=False)
    assert ok.tolist() == [True, False, False, False, True]
    assert [g[0] for g in got] == [0, 4]
    burst = encode_packets_cdr([b"a", b"b"], 1)
    huge_count = burst[:4] + (10**6).to_bytes(4, "little") + burst[8:]
    got, ok = _parse([burst[:-1], huge_count, burst], burst=True)
    assert ok.tolist() == [False, False, True] and [g[0] for g in got] == [2, 2]


def test_encoder_input_errors() -> None:
    with pytest.raises(ValueError, match="stamp_ns must be an int in"):
        encode_packet_cdr(b"", -1)
    with pytest.raises(ValueError, match="receiver_port must be an int in"):
        encode_packet_cdr(b"", 0, 1, 70000)
    with pytest.raises(ValueError, match=r"sender_ip must be 4 bytes"):
        encode_packet_cdr(b"", 0, sender_ip=(1, 2, 3))
    with pytest.raises(DecodeError, match="got 2 payloads but 1 stamps"):
        encode_packets_cdr([b"", b""], [1])


def test_typestore_has_the_sensor_types() -> None:
    store = get_typestore()
    for name in MSG_DEFINITIONS:
        assert name in store.fielddefs and name in get_ros1_typestore().fielddefs
    assert "MSG: std_msgs/Header" in message_definition("velodyne_msgs/msg/VelodyneScan")
    assert "uint8[1206] data" in message_definition("velodyne_msgs/msg/VelodynePacket")
    ros1_def, md5 = get_ros1_typestore().generate_msgdef("sensor_msgs/msg/PointCloud2")
    assert md5 == "1158d486dd51d683ce2f1be655c3c181"  # the ROS 1 Noetic PointCloud2 MD5
    with pytest.raises(DecodeError, match=r"'nope_msgs/msg/X' is not in the typestore"):
        message_definition("nope_msgs/msg/X")
    with pytest.raises(DecodeError, match=r"'nope_msgs/msg/X' is not in the typestore"):
        deserialize("nope_msgs/msg/X", b"")
    with pytest.raises(
        DecodeError, match=r"cannot deserialize 3 bytes as 'ethernet_msgs/msg/Packet'"
    ):
        deserialize(PACKET, b"\x00\x01\x00")


def test_register_definition() -> None:
    assert register_definition(PACKET, "garbage that would not parse") == []  # already known
    assert register_definition(
        "rdbev_cdr_test/msg/A",
        "uint8 a\nrdbev_cdr_test/B b\n" + "=" * 80 + "\nMSG: rdbev_cdr_test/B\nint32 c\n",
    ) == [
        "rdbev_cdr_test/msg/A",
        "rdbev_cdr_test/msg/B",
    ]
    assert (
        deserialize("rdbev_cdr_test/msg/A", b"\x00\x01\x00\x00\x07\x00\x00\x00\x05\x00\x00\x00").b.c
        == 5
    )
    with pytest.raises(DecodeError, match="cannot parse the embedded definition"):
        register_definition("rdbev_cdr_test/msg/Bad", "uint8[[ x")
    with pytest.raises(DecodeError, match="encoding 'protobuf' of"):
        register_definition("rdbev_cdr_test/msg/P", "x", "protobuf")
