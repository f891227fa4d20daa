"""Stream kinds: from the message type, and for UDP capture streams from the content."""

from __future__ import annotations

from collections.abc import Sequence

from ..radar import looks_like_sms
from ..records import StreamKind
from ._msgdefs import PACKET, PACKETS, RADAR_CUBE, VELODYNE_SCAN

__all__ = ["DATAGRAM_MSGTYPES", "kind_of_msgtype", "kind_of_udp"]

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


def kind_of_udp(first_payloads: Sequence[bytes]) -> StreamKind:
    """RADAR_DATAGRAMS when every sampled first datagram is an SMS datagram (start byte,
    header length, header CRC: :func:`rdbev_data.radar.looks_like_sms`)."""
    if first_payloads and all(looks_like_sms(p) for p in first_payloads):
        return StreamKind.RADAR_DATAGRAMS
    return StreamKind.OTHER
