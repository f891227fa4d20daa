"""Stream kinds: from the message type, and for UDP capture streams from the content."""

from __future__ import annotations

from collections.abc import Sequence

from rdbev_data.records import StreamKind

from ._msgdefs import PACKET, PACKETS, RADAR_CUBE, VELODYNE_SCAN

__all__ = ["DATAGRAM_MSGTYPES", "kind_of_msgtype", "kind_of_udp", "sms_header_ok"]

DATAGRAM_MSGTYPES = frozenset({PACKET, PACKETS})

_KIND_BY_MSGTYPE = {
    "sensor_msgs/msg/PointCloud2": StreamKind.LIDAR_POINTS,
    VELODYNE_SCAN: StreamKind.LIDAR_PACKETS,
    PACKET: StreamKind.RADAR_DATAGRAMS,
    PACKETS: StreamKind.RADAR_DATAGRAMS,
    RADAR_CUBE: StreamKind.RADAR_CUBE,
}


def kind_of_msgtype(msgtype: str) -> StreamKind:
    return _KIND_BY_MSGTYPE.get(msgtype, StreamKind.OTHER)


def _crc16_ccitt_false(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def sms_header_ok(payload: bytes) -> bool:
    """Minimal SMS transport check: start byte 0x7E, plausible header length, header CRC
    (CRC-16/CCITT-FALSE over bytes [0, H-2)) as in ``sms-cube-stream.md`` layer 1.

    Used only to classify UDP streams; the radar decoder does the full check.
    """
    if len(payload) < 12 or payload[0] != 0x7E:
        return False
    header_len = payload[2]
    if header_len < 12 or header_len > len(payload):
        return False
    crc = int.from_bytes(payload[header_len - 2 : header_len], "big")
    return _crc16_ccitt_false(payload[: header_len - 2]) == crc


def _looks_like_sms(payload: bytes) -> bool:
    try:  # prefer the radar decoder's check once it exists; never require it
        from rdbev_data.radar import looks_like_sms  # type: ignore[attr-defined]
    except ImportError:
        return sms_header_ok(payload)
    return bool(looks_like_sms(payload))


def kind_of_udp(first_payloads: Sequence[bytes]) -> StreamKind:
    """RADAR_DATAGRAMS when every sampled first datagram is an SMS datagram."""
    if first_payloads and all(_looks_like_sms(bytes(p)) for p in first_payloads):
        return StreamKind.RADAR_DATAGRAMS
    return StreamKind.OTHER
