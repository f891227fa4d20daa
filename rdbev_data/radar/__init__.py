"""Smartmicro radar cube stream: SMS datagrams -> :class:`~rdbev_data.records.CubeFrame`.

- :class:`CubeAssembler` reassembles frames from :class:`~rdbev_data.records.DatagramBatch`
  es (bulk-parsed, numba kernels), counting everything in :class:`AssemblyStats`;
  :func:`scan_headers` only counts.
- :func:`encode_frame_datagrams` is the encoder (simulator, round-trip tests);
  :func:`inject_faults` with a :class:`FaultSpec` damages a datagram list.
- Single-datagram helpers: :func:`looks_like_sms`, ``parse_*`` / ``encode_*`` of the
  transport, debug, port and cube headers.
- :func:`decode_radar_cube_msg` / :func:`encode_radar_cube_msg`: already-assembled
  ``edgefirst_msgs/msg/RadarCube`` messages.

The wire format is described in ``docs/RADAR_WIRE_FORMAT.md``.
"""

from ._assemble import MAX_CUBE_BYTES, CubeAssembler, FrameTimes, scan_headers
from ._bulk import BAD_REASONS, BadReason, ParsedDatagrams, make_datagram_batch, parse_datagrams
from ._crc import crc16_batch, crc16_ccitt_false
from ._cube import MISSING_VALUE, decode_cube_bytes, strides_consistent
from ._edgefirst import (
    RADAR_CUBE_MSGDEF,
    RADAR_CUBE_MSGTYPE,
    RadarCubeDim,
    decode_radar_cube_msg,
    encode_radar_cube_msg,
)
from ._encode import DEFAULT_BIN_PROPERTIES, WIRE_AXIS_ORDER, encode_frame_datagrams
from ._faults import FAULT_COUNTS, FaultSpec, inject_faults
from ._headers import (
    PORT_ID_CUBE,
    PORT_ID_FOOTER,
    PORT_ID_TARGET_LIST,
    AppProtocol,
    CubeHeader,
    DebugFlag,
    DebugHeader,
    EncodeError,
    PortHeader,
    SmsHeader,
    TransportFlag,
    encode_bin_properties,
    encode_cube_header,
    encode_debug_header,
    encode_port_header,
    encode_sms_header,
    looks_like_sms,
    parse_bin_properties,
    parse_cube_header,
    parse_debug_header,
    parse_port_header,
    parse_sms_header,
    transport_header_length,
)
from ._stats import FRAME_REASONS, AssemblyStats, PortStats

__all__ = [
    "AppProtocol",
    "AssemblyStats",
    "BAD_REASONS",
    "BadReason",
    "CubeAssembler",
    "CubeHeader",
    "DEFAULT_BIN_PROPERTIES",
    "DebugFlag",
    "DebugHeader",
    "EncodeError",
    "FAULT_COUNTS",
    "FRAME_REASONS",
    "FaultSpec",
    "FrameTimes",
    "MAX_CUBE_BYTES",
    "MISSING_VALUE",
    "PORT_ID_CUBE",
    "PORT_ID_FOOTER",
    "PORT_ID_TARGET_LIST",
    "ParsedDatagrams",
    "PortHeader",
    "PortStats",
    "RADAR_CUBE_MSGDEF",
    "RADAR_CUBE_MSGTYPE",
    "RadarCubeDim",
    "SmsHeader",
    "TransportFlag",
    "WIRE_AXIS_ORDER",
    "crc16_batch",
    "crc16_ccitt_false",
    "decode_cube_bytes",
    "decode_radar_cube_msg",
    "encode_bin_properties",
    "encode_cube_header",
    "encode_debug_header",
    "encode_frame_datagrams",
    "encode_port_header",
    "encode_radar_cube_msg",
    "encode_sms_header",
    "inject_faults",
    "looks_like_sms",
    "make_datagram_batch",
    "parse_bin_properties",
    "parse_cube_header",
    "parse_datagrams",
    "parse_debug_header",
    "parse_port_header",
    "parse_sms_header",
    "scan_headers",
    "strides_consistent",
    "transport_header_length",
]
