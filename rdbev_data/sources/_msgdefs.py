"""Message definitions (ROS 2 ``.msg`` text) of the non-standard types rdbev reads and writes.

One place for these texts: :func:`rdbev_data.sources.get_typestore` registers them, and the
writers embed definitions generated from the registered types, so a log written here opens
in Foxglove and ``ros2 bag`` without the packages installed.

``ethernet_msgs`` follows UniBwTAS/ethernet_msgs (``Packet.msg``; ``Packets.msg`` is a bare
``Packet[] packets`` burst without a header of its own).
"""

from __future__ import annotations

__all__ = ["MSG_DEFINITIONS", "PACKET", "PACKETS", "RADAR_CUBE", "VELODYNE_PACKET", "VELODYNE_SCAN"]

PACKET = "ethernet_msgs/msg/Packet"
PACKETS = "ethernet_msgs/msg/Packets"
VELODYNE_SCAN = "velodyne_msgs/msg/VelodyneScan"
VELODYNE_PACKET = "velodyne_msgs/msg/VelodynePacket"
RADAR_CUBE = "edgefirst_msgs/msg/RadarCube"

# Dependencies first: a type is registered after the types it uses.
MSG_DEFINITIONS: dict[str, str] = {
    PACKET: (
        "std_msgs/Header header\n"
        "uint8[4] sender_ip\n"
        "uint16 sender_port\n"
        "uint8[4] receiver_ip\n"
        "uint16 receiver_port\n"
        "uint8[] payload\n"
    ),
    PACKETS: "ethernet_msgs/Packet[] packets\n",
    VELODYNE_PACKET: "builtin_interfaces/Time stamp\nuint8[1206] data\n",
    VELODYNE_SCAN: "std_msgs/Header header\nvelodyne_msgs/VelodynePacket[] packets\n",
    RADAR_CUBE: (
        "std_msgs/Header header\n"
        "uint64 timestamp\n"
        "uint32 frame_id\n"
        "uint8[] layout\n"
        "uint16[] shape\n"
        "float32[] scales\n"
        "int16[] cube\n"
        "bool is_complex\n"
    ),
}
