"""Typed records passed between pipeline stages.

sources -> (:class:`StreamInfo`, :class:`RawMessage`, :class:`DatagramBatch`)
radar   -> :class:`CubeFrame`
lidar   -> :class:`LidarFrame`
sync    -> :class:`PairResult`

Arrays are numpy; shapes, dtypes and frames are given per field.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "BinProperties",
    "CubeFrame",
    "DatagramBatch",
    "LidarFrame",
    "PairResult",
    "RawMessage",
    "StreamInfo",
    "StreamKind",
]


class StreamKind(enum.StrEnum):
    """What a stream carries, decided from its message type and content."""

    RADAR_DATAGRAMS = "radar-datagrams"  # SMS datagrams: UDP in captures, Packet(s) topics
    RADAR_CUBE = "radar-cube"  # assembled cubes, e.g. edgefirst_msgs/msg/RadarCube
    LIDAR_POINTS = "lidar-points"  # sensor_msgs/msg/PointCloud2
    LIDAR_PACKETS = "lidar-packets"  # velodyne_msgs/msg/VelodyneScan
    OTHER = "other"


@dataclass(frozen=True)
class StreamInfo:
    """One stream of a log: a topic of a bag/MCAP, or one UDP port of a capture.

    ``name`` is the topic, or ``"udp:<port>"`` for capture datagrams.  ``msgtype`` is the
    ROS type name (``"sensor_msgs/msg/PointCloud2"``) or ``"udp"``.  ``count`` messages
    from ``start_ns`` to ``end_ns`` (log/receive time).
    """

    name: str
    msgtype: str
    kind: StreamKind
    source: str
    count: int = 0
    start_ns: int = 0
    end_ns: int = 0
    serialization: str = "cdr"  # "cdr" (ROS 2 / MCAP), "ros1", or "raw" (capture payload)

    @property
    def rate_hz(self) -> float:
        span = (self.end_ns - self.start_ns) * 1e-9
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0


@dataclass(frozen=True)
class RawMessage:
    """One message of a log: ``payload`` is the serialized message (CDR or ROS 1 bytes)
    or, for capture streams, the UDP payload.  ``time_ns`` is the log/receive time."""

    stream: str
    time_ns: int
    payload: bytes | memoryview


@dataclass
class DatagramBatch:
    """Many SMS datagrams in one buffer, for bulk parsing.

    Datagram i is ``data[offsets[i]:offsets[i+1]]``, received at ``time_ns[i]``
    (int64 ns) on UDP port ``udp_port[i]`` (int32, -1 when not known, e.g. from a
    Packet message without ports).  ``header_stamp_ns[i]`` is the ROS header stamp of the
    carrying message, or -1.
    """

    data: np.ndarray  # uint8 (nbytes,)
    offsets: np.ndarray  # int64 (n + 1,)
    time_ns: np.ndarray  # int64 (n,)
    udp_port: np.ndarray  # int32 (n,)
    stream: str = ""
    header_stamp_ns: np.ndarray | None = None  # int64 (n,) or None

    def __len__(self) -> int:
        return int(self.offsets.shape[0] - 1)


@dataclass(frozen=True)
class BinProperties:
    """Bin properties sent in the frame footer."""

    speed_per_bin_mps: float
    range_per_bin_m: float
    bins_per_speed: float


@dataclass
class CubeFrame:
    """One radar frame as the radar produced it.

    ``cube`` is int16 (chirp, rx, range, doppler, 2) with the last axis (real, imag), no
    Doppler shift, no range flip.  ``time_ns`` is the receive time of the start-of-frame
    datagram; ``sensor_time`` the port header timestamp as sent (sensor clock ticks);
    ``header_stamp_ns`` the carrying message's header stamp (-1 when none).
    ``missing_fraction`` is the fraction of cube elements that never arrived (filled
    with 32767 + 32767j); 0.0 for a complete frame.
    """

    cube: np.ndarray
    frame_counter: int
    sensor_time: int
    time_ns: int
    complete: bool = True
    missing_fraction: float = 0.0
    bin_properties: BinProperties | None = None
    header_stamp_ns: int = -1
    first_range_gate: int = 0
    element_type: int = 0
    provenance: str = "strides"  # "strides" (header strides used) or "fallback-order"
    udp_port: int = -1


@dataclass
class LidarFrame:
    """One LiDAR scan: ``points`` float32 (N, 4) x, y, z, intensity in the LiDAR frame,
    non-finite points removed (``dropped_nonfinite`` counts them)."""

    points: np.ndarray
    time_ns: int
    header_stamp_ns: int = -1
    dropped_nonfinite: int = 0


@dataclass
class PairResult:
    """Nearest-neighbour pairing of two time series.

    ``radar_index[k]`` and ``lidar_index[k]`` (int64) form pair k, in time order;
    ``offset_ns[k]`` = radar time - lidar time.
    """

    radar_index: np.ndarray
    lidar_index: np.ndarray
    offset_ns: np.ndarray
    unpaired_radar: int = 0
    unpaired_lidar: int = 0
    stats: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.radar_index.shape[0])
