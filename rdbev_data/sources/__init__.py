"""Raw vehicle logs in, typed messages and datagram batches out; log writers.

Readers (one per container, behind the :class:`LogReader` protocol, picked by content
through :data:`READERS`): classic pcap and pcapng captures (UDP streams named
``"udp:<dst port>"``), ROS 1 bags, ROS 2 bags (directory or ``.db3``), plain MCAP.
:func:`open_recording` merges the logs of one drive by time.  ``messages()`` yields CDR
payloads (ROS 1 converted) or raw UDP payloads; ``datagram_batches()`` packs radar
datagrams of capture streams and ``ethernet_msgs`` Packet/Packets topics into
:class:`~rdbev_data.records.DatagramBatch` es without per-datagram Python work.

Writers: :class:`LogWriter` for MCAP, rosbag2, rosbag1 and pcap; :func:`encode_packet_cdr`
for ``ethernet_msgs/msg/Packet`` messages.  Types: :func:`get_typestore`,
:func:`deserialize`.
"""

from ._base import LogNotFoundError, LogReader, LogWriteError, TruncatedLogError
from ._cdr import encode_packet_cdr, encode_packets_cdr, parse_packet_messages
from ._kinds import kind_of_msgtype
from ._mcap import McapLogReader
from ._msgdefs import MSG_DEFINITIONS
from ._pcap import PcapReader
from ._pcapng import PcapngReader
from ._recording import Recording, open_recording
from ._registry import READERS, detect_format, open_log
from ._rosbag import Rosbag1Reader, Rosbag2Reader
from ._typestore import (
    deserialize,
    get_ros1_typestore,
    get_typestore,
    message_definition,
    register_definition,
)
from ._writers import WRITER_FORMATS, LogWriter

__all__ = [
    "MSG_DEFINITIONS",
    "READERS",
    "WRITER_FORMATS",
    "LogNotFoundError",
    "LogReader",
    "LogWriteError",
    "LogWriter",
    "McapLogReader",
    "PcapReader",
    "PcapngReader",
    "Recording",
    "Rosbag1Reader",
    "Rosbag2Reader",
    "TruncatedLogError",
    "deserialize",
    "detect_format",
    "encode_packet_cdr",
    "encode_packets_cdr",
    "get_ros1_typestore",
    "get_typestore",
    "kind_of_msgtype",
    "message_definition",
    "open_log",
    "open_recording",
    "parse_packet_messages",
    "register_definition",
]
