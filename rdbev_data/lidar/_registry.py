"""Which decoder reads which LiDAR message type: one registry line per decoder."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

from ..errors import DecodeError
from ..records import LidarFrame
from ._pointcloud2 import decode_pointcloud2
from ._velodyne import decode_velodyne_scan

__all__ = ["LIDAR_DECODERS", "LidarDecoder", "decode_lidar"]


class LidarDecoder(Protocol):
    """CDR bytes of one message + its log time -> one scan."""

    def __call__(self, cdr: bytes | memoryview, time_ns: int, /) -> LidarFrame: ...


LIDAR_DECODERS: Mapping[str, LidarDecoder] = {
    "sensor_msgs/msg/PointCloud2": decode_pointcloud2,
    "velodyne_msgs/msg/VelodyneScan": decode_velodyne_scan,
}


def decode_lidar(msgtype: str, cdr: bytes | memoryview, time_ns: int) -> LidarFrame:
    """Decode one LiDAR message of ROS type ``msgtype`` (``pkg/msg/Type``; the ROS 1
    spelling ``pkg/Type`` is accepted too)."""
    parts = msgtype.split("/")
    key = f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype
    decoder = LIDAR_DECODERS.get(key)
    if decoder is None:
        raise DecodeError(
            f"no LiDAR decoder for message type {msgtype!r}; supported: "
            f"{', '.join(sorted(LIDAR_DECODERS))}"
        )
    return decoder(cdr, time_ns)
