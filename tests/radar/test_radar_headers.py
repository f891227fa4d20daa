"""Single-datagram header parsing and encoding, every error branch."""

from __future__ import annotations

import struct

import pytest

from rdbev_data import radar
from rdbev_data.errors import DecodeError
from rdbev_data.records import BinProperties


def _datagram(payload: bytes = b"\x00" * 24, **kw) -> bytes:
    return radar.encode_sms_header(len(payload), kw.pop("app_protocol", 8), **kw) + payload


def test_real_capture_header_bytes():
    # First datagram header of the public UMRR capture, byte for byte.
    head = bytes.fromhex("7e01120138080000000d00000002f0cdf634")
    assert radar.encode_sms_header(0x138, 8, message_counter=0, client_id=0x0002F0CD) == head
    h = radar.parse_sms_header(head + bytes(0x138))
    assert (h.version, h.header_length, h.payload_length, h.app_protocol, h.flags) == (
        1,
        18,
        312,
        8,
        0x0D,
    )
    assert (h.message_counter, h.client_id, h.data_id, h.segmentation) == (
        0,
        0x0002F0CD,
        None,
        None,
    )
    assert h.crc == 0xF634


@pytest.mark.parametrize(
    ("fields", "length"),
    [
        ({"message_counter": None, "client_id": None}, 12),
        ({"message_counter": 5, "client_id": None}, 14),
        ({"message_counter": 5, "client_id": 9}, 18),
        ({"message_counter": 5, "client_id": 9, "data_id": 3}, 20),
        ({"message_counter": 5, "client_id": 9, "data_id": 3, "segmentation": 2}, 22),
        ({"message_counter": None, "client_id": None, "segmentation": 2}, 14),
    ],
)
def test_optional_fields_round_trip(fields, length):
    dg = _datagram(**fields)
    h = radar.parse_sms_header(dg)
    assert h.header_length == length == radar.transport_header_length(h.flags)
    for name, value in fields.items():
        assert getattr(h, name) == value
    assert h.flags & radar.TransportFlag.NO_PAYLOAD_CRC
    assert radar.looks_like_sms(dg)


def test_parse_errors_name_the_reason():
    good = _datagram()
    with pytest.raises(DecodeError, match=r"^start_byte: first byte is 0x00"):
        radar.parse_sms_header(b"\x00" + good[1:])
    with pytest.raises(
        DecodeError, match=r"^length: datagram of 5 bytes is shorter than the 12-byte"
    ):
        radar.parse_sms_header(good[:5])
    with pytest.raises(DecodeError, match=r"^length: datagram of 0 bytes"):
        radar.parse_sms_header(b"")
    with pytest.raises(
        DecodeError, match=r"^header_length: header length byte is 17 but flags 0x0000000d imply 18"
    ):
        radar.parse_sms_header(good[:2] + b"\x11" + good[3:])
    with pytest.raises(
        DecodeError, match=r"^length: datagram of 41 bytes is shorter than header 18 \+ payload 24"
    ):
        radar.parse_sms_header(good[:-1])
    bad_crc = bytearray(good)
    bad_crc[17] ^= 1
    with pytest.raises(DecodeError, match=r"^crc: header CRC is 0x"):
        radar.parse_sms_header(bytes(bad_crc))


def test_encode_errors():
    with pytest.raises(radar.EncodeError, match=r"payload_length 70000 does not fit"):
        radar.encode_sms_header(70000, 5)
    with pytest.raises(radar.EncodeError, match=r"message_counter 65536 does not fit"):
        radar.encode_sms_header(1, 5, message_counter=65536)
    with pytest.raises(radar.EncodeError, match=r"client_id -1 does not fit"):
        radar.encode_sms_header(1, 5, client_id=-1)
    with pytest.raises(radar.EncodeError, match=r"data_id 65536"):
        radar.encode_sms_header(1, 5, data_id=65536)
    with pytest.raises(radar.EncodeError, match=r"segmentation 65536"):
        radar.encode_sms_header(1, 5, segmentation=65536)
    with pytest.raises(radar.EncodeError, match=r"app_protocol 256"):
        radar.encode_sms_header(1, 256)
    with pytest.raises(radar.EncodeError, match=r"version 300"):
        radar.encode_sms_header(1, 5, version=300)


def test_looks_like_sms():
    good = _datagram()
    assert radar.looks_like_sms(good)
    assert radar.looks_like_sms(memoryview(good))
    assert radar.looks_like_sms(good + b"trailing bytes are allowed")
    assert not radar.looks_like_sms(b"")
    assert not radar.looks_like_sms(b"\x7e" * 11)
    assert not radar.looks_like_sms(b"\x00" + good[1:])  # start byte
    assert not radar.looks_like_sms(good[:1] + b"\x00" + good[2:])  # version 0
    assert not radar.looks_like_sms(good[:1] + b"\x10" + good[2:])  # version 16
    assert not radar.looks_like_sms(good[:2] + b"\x0c" + good[3:])  # header length vs flags
    assert not radar.looks_like_sms(good[:-1])  # shorter than H + L
    flipped = bytearray(good)
    flipped[12] ^= 0x40
    assert not radar.looks_like_sms(bytes(flipped))  # CRC
    # a DNS-like datagram, like the non-SMS one in the real capture
    assert not radar.looks_like_sms(bytes.fromhex("000000000003000000000000055f69707073"))


def test_debug_header():
    raw = radar.encode_debug_header(radar.DebugHeader(0xDEADBEEF, 3, 9))
    assert raw == bytes.fromhex("deadbeef03090000")
    assert radar.parse_debug_header(b"xx" + raw, 2) == radar.DebugHeader(0xDEADBEEF, 3, 9)
    with pytest.raises(DecodeError, match=r"debug header: payload of 7 bytes ends before"):
        radar.parse_debug_header(raw[:7])
    with pytest.raises(radar.EncodeError, match=r"frame_counter 4294967296"):
        radar.encode_debug_header(radar.DebugHeader(2**32, 0))
    with pytest.raises(radar.EncodeError, match=r"debug flags 256"):
        radar.encode_debug_header(radar.DebugHeader(1, 256))
    with pytest.raises(radar.EncodeError, match=r"frame_delay -1"):
        radar.encode_debug_header(radar.DebugHeader(1, 0, -1))


def test_port_header():
    # the port header of the real capture's first datagram
    raw = bytes.fromhex("0000004200020001000000032910cd9c0000013801000200")
    header = radar.PortHeader(66, 2, 1, 13573868956, 312, 1, 0, 2, 0)
    assert radar.parse_port_header(raw) == header
    assert radar.encode_port_header(header) == raw
    assert not header.little_endian and radar.PortHeader(5, body_endianness=2).little_endian
    with pytest.raises(
        DecodeError, match=r"port header: payload of 23 bytes ends before the 24-byte"
    ):
        radar.parse_port_header(raw[:23])
    with pytest.raises(DecodeError, match=r"body endianness byte is 3; expected 1 \(big\) or 2"):
        radar.parse_port_header(raw[:20] + b"\x03" + raw[21:])
    with pytest.raises(radar.EncodeError, match=r"body_endianness 0: use 1"):
        radar.encode_port_header(radar.PortHeader(5, body_endianness=0))
    with pytest.raises(radar.EncodeError, match=r"port_id -1"):
        radar.encode_port_header(radar.PortHeader(-1))
    with pytest.raises(radar.EncodeError, match=r"timestamp"):
        radar.encode_port_header(radar.PortHeader(5, timestamp=2**64))
    with pytest.raises(radar.EncodeError, match=r"port_size"):
        radar.encode_port_header(radar.PortHeader(5, port_size=2**32))
    with pytest.raises(radar.EncodeError, match=r"does not fit its fields"):
        radar.encode_port_header(radar.PortHeader(5, interface_major=40000))


@pytest.mark.parametrize("little_endian", [False, True])
def test_cube_header(little_endian):
    h = radar.CubeHeader(0, 2, 4096, 4, 512, 819200, 200, 3, 128, 8, 2, 4, 7, 5)
    raw = radar.encode_cube_header(h, little_endian=little_endian)
    assert len(raw) == 40 and raw[34:39] == bytes(5) and raw[39] == 5
    assert radar.parse_cube_header(raw, little_endian=little_endian) == h
    want = struct.pack(("<" if little_endian else ">") + "i", 4096)
    assert raw[8:12] == want
    assert h.n_elements == 2 * 200 * 8 * 128 and h.volume_bytes == 4 * h.n_elements
    assert h.problem() is None
    with pytest.raises(
        DecodeError, match=r"cube header: payload of 39 bytes ends before the 40-byte"
    ):
        radar.parse_cube_header(raw[:39])
    with pytest.raises(radar.EncodeError, match=r"cube header .* does not fit"):
        radar.encode_cube_header(radar.CubeHeader(0, 2, 4, 4, 4, 4, 40000, 0, 1, 1, 1))


def test_cube_header_problems():
    base = dict(
        imag_offset=0, real_offset=2, range_stride=4, doppler_stride=4, rx_stride=4, chirp_stride=4
    )
    assert (
        "n_range is 0"
        in radar.CubeHeader(
            **base, n_range=0, first_range_gate=0, n_doppler=1, n_rx=1, n_chirp=1
        ).problem()
    )
    assert (
        "n_chirp is -1"
        in radar.CubeHeader(
            **base, n_range=1, first_range_gate=0, n_doppler=1, n_rx=1, n_chirp=-1
        ).problem()
    )
    h = radar.CubeHeader(
        **base, n_range=1, first_range_gate=0, n_doppler=1, n_rx=1, n_chirp=1, element_size=8
    )
    assert "element size is 8" in h.problem()
    h = radar.CubeHeader(
        **base, n_range=1, first_range_gate=0, n_doppler=1, n_rx=1, n_chirp=1, padding_bytes=-2
    )
    assert "padding is -2" in h.problem()


@pytest.mark.parametrize("little_endian", [False, True])
def test_bin_properties(little_endian):
    props = BinProperties(0.125, 0.3125, 8.0)
    raw = radar.encode_bin_properties(props, little_endian=little_endian)
    assert raw[:4] == struct.pack(("<" if little_endian else ">") + "f", 0.125)
    assert radar.parse_bin_properties(raw, little_endian=little_endian) == props
    with pytest.raises(DecodeError, match=r"footer: payload of 11 bytes ends before the 12-byte"):
        radar.parse_bin_properties(raw[:11])
