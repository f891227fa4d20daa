"""LiDAR messages -> points.

Decoders turn one message's CDR bytes into a :class:`~rdbev_data.records.LidarFrame`
(float32 (N, 4) x, y, z, intensity in the LiDAR frame, columns named by
:class:`PointColumn`, non-finite points dropped and counted):

- :func:`decode_pointcloud2` reads ``sensor_msgs/msg/PointCloud2`` of any field layout;
  :func:`encode_pointcloud2` writes the Velodyne driver's XYZIRT layout (used by the
  simulator and tests).
- :func:`decode_velodyne_scan` decodes raw ``velodyne_msgs/msg/VelodyneScan`` packets
  with velodyne-decoder.

:data:`LIDAR_DECODERS` maps message types to decoders; :func:`decode_lidar` dispatches.
"""

from ._pointcloud2 import (
    EncodeError,
    PointField,
    PointFieldType,
    decode_pointcloud2,
    encode_pointcloud2,
    read_pointcloud2_layout,
)
from ._points import PointColumn
from ._registry import LIDAR_DECODERS, LidarDecoder, decode_lidar
from ._velodyne import VELODYNE_PACKET_BYTES, decode_velodyne_scan, read_velodyne_packets

__all__ = [
    "EncodeError",
    "LIDAR_DECODERS",
    "LidarDecoder",
    "PointColumn",
    "PointField",
    "PointFieldType",
    "VELODYNE_PACKET_BYTES",
    "decode_lidar",
    "decode_pointcloud2",
    "decode_velodyne_scan",
    "encode_pointcloud2",
    "read_pointcloud2_layout",
    "read_velodyne_packets",
]
