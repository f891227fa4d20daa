"""velodyne_msgs/msg/VelodyneScan -> points, through the velodyne-decoder package.

Message layout (CDR): ``std_msgs/Header header``, ``VelodynePacket[] packets`` with
``VelodynePacket = builtin_interfaces/Time stamp, uint8[1206] data`` (a fixed array: no
length prefix).  The packets are sliced out by offset and handed to
``velodyne_decoder.ScanDecoder``, which detects the model from the packets' factory
bytes (VLS-128 / Alpha Prime: 0xA1) and applies its bundled calibration.
"""

from __future__ import annotations

import velodyne_decoder as vd

from ..errors import DecodeError
from ..records import LidarFrame
from ._cdr import CdrReader
from ._points import PointColumn, empty_points, make_frame

__all__ = ["VELODYNE_PACKET_BYTES", "decode_velodyne_scan", "read_velodyne_packets"]

VELODYNE_PACKET_BYTES = vd.PACKET_SIZE  # 1206
_STAMP_BYTES = 8
# Where each output column sits in velodyne-decoder's (N, 8) float32 output.
_DECODER_COLUMNS = [vd.PointField[column.name] for column in PointColumn]


def read_velodyne_packets(cdr: bytes | memoryview) -> tuple[int, list[tuple[int, int]]]:
    """(header stamp ns, [(packet stamp ns, byte offset of its 1206 data bytes)])."""
    r = CdrReader(cdr, "VelodyneScan")
    header_stamp_ns = r.stamp_ns("header.stamp")
    r.string("header.frame_id")
    count = r.sequence_length("packets", _STAMP_BYTES + VELODYNE_PACKET_BYTES)
    packets = []
    for i in range(count):
        stamp_ns = r.stamp_ns(f"packets[{i}].stamp")
        packets.append((stamp_ns, r.skip(VELODYNE_PACKET_BYTES, f"packets[{i}].data")))
    return header_stamp_ns, packets


def decode_velodyne_scan(
    cdr: bytes | memoryview, time_ns: int, config: vd.Config | None = None
) -> LidarFrame:
    """Decode one ``velodyne_msgs/msg/VelodyneScan`` CDR message into float32 (N, 4)
    x, y, z, intensity in the LiDAR frame (x forward, y left, z up).

    ``config`` is a ``velodyne_decoder.Config`` (default: model detected from the
    packets, bundled calibration, ranges 0.1..200 m).  A scan without packets gives an
    empty frame.  Packets the decoder rejects (unknown model byte, ...) raise
    :class:`DecodeError`.
    """
    header_stamp_ns, packets = read_velodyne_packets(cdr)
    if not packets:
        # velodyne-decoder 3.x crashes (SIGSEGV) on an empty packet list.
        return make_frame(empty_points(), time_ns, header_stamp_ns)
    buf = bytes(cdr)
    # Building the vector from a list is twice as fast as appending packet by packet.
    vector = vd.PacketVector(
        [
            vd.VelodynePacket(stamp_ns * 1e-9, buf[offset : offset + VELODYNE_PACKET_BYTES])
            for stamp_ns, offset in packets
        ]
    )
    decoder = vd.ScanDecoder(config if config is not None else vd.Config())
    try:
        _, decoded = decoder.decode(vector)
    except RuntimeError as exc:
        raise DecodeError(
            f"VelodyneScan with {len(packets)} packets: velodyne-decoder rejected it: {exc}"
        ) from None
    points = decoded[:, _DECODER_COLUMNS] if decoded.shape[0] else empty_points()
    return make_frame(points, time_ns, header_stamp_ns)
