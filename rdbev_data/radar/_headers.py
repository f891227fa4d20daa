"""The fixed headers of the SMS cube stream, one datagram at a time.

Layers (see ``docs/RADAR_WIRE_FORMAT.md``): the SMS transport header (every datagram,
big-endian, header CRC), the debug header (application protocol 5, big-endian), the
generic port header (big-endian; its endianness byte governs the body after it), the
40-byte cube header and the footer's bin properties (both in body byte order).

These scalar functions serve the encoder, tests and single-datagram tools; the
assembler parses whole batches with :mod:`._bulk` and uses them once per frame only.
"""

from __future__ import annotations

import dataclasses
import enum
import struct
from dataclasses import dataclass

from ..errors import DecodeError, RdbevError
from ..records import BinProperties
from ._crc import crc16_ccitt_false

__all__ = [
    "AppProtocol",
    "CUBE_HEADER_SIZE",
    "CubeHeader",
    "DEBUG_HEADER_SIZE",
    "DebugFlag",
    "DebugHeader",
    "EncodeError",
    "FOOTER_BODY_SIZE",
    "MIN_TRANSPORT_HEADER",
    "PORT_HEADER_SIZE",
    "PORT_ID_CUBE",
    "PORT_ID_FOOTER",
    "PORT_ID_TARGET_LIST",
    "PortHeader",
    "START_BYTE",
    "SmsHeader",
    "TransportFlag",
    "encode_bin_properties",
    "encode_cube_header",
    "encode_debug_header",
    "encode_port_header",
    "encode_sms_header",
    "looks_like_sms",
    "parse_bin_properties",
    "parse_cube_header",
    "parse_debug_header",
    "parse_port_header",
    "parse_sms_header",
    "transport_header_length",
]

START_BYTE = 0x7E
MIN_TRANSPORT_HEADER = 12  # fixed 10 bytes + 2 CRC bytes
DEBUG_HEADER_SIZE = 8
PORT_HEADER_SIZE = 24
CUBE_HEADER_SIZE = 40
FOOTER_BODY_SIZE = 12  # 3 x f32 bin properties
PORT_ID_CUBE = 5
PORT_ID_FOOTER = 63
PORT_ID_TARGET_LIST = 66


class EncodeError(RdbevError, ValueError):
    """A frame or header field cannot be written in the SMS wire format."""


class AppProtocol(enum.IntEnum):
    """Application protocol byte of the transport header."""

    DEBUG = 5  # debug stream: radar cubes
    LOG = 6
    PORT_DATA = 8  # target lists and other ports


class TransportFlag(enum.IntFlag):
    """Transport header flag bits; the optional fields follow in this bit order."""

    MESSAGE_COUNTER = 1 << 0  # u16
    NO_PAYLOAD_CRC = 1 << 2
    CLIENT_ID = 1 << 3  # u32
    DATA_ID = 1 << 5  # u16
    SEGMENTATION = 1 << 6  # u16


class DebugFlag(enum.IntEnum):
    """Debug header flags: what the datagram carries after the debug header."""

    DATA = 0
    START = 1
    END = 2
    FOOTER = 3


# the optional transport header fields in wire order, after the flags: (SmsHeader
# field, the flag saying it is present, its struct format)
_OPTIONAL_FIELDS = (
    ("message_counter", TransportFlag.MESSAGE_COUNTER, ">H"),
    ("client_id", TransportFlag.CLIENT_ID, ">I"),
    ("data_id", TransportFlag.DATA_ID, ">H"),
    ("segmentation", TransportFlag.SEGMENTATION, ">H"),
)


def transport_header_length(flags: int) -> int:
    """Header length H (CRC included) that ``flags`` imply: 12 + the optional fields."""
    return MIN_TRANSPORT_HEADER + sum(
        struct.calcsize(fmt) for _, bit, fmt in _OPTIONAL_FIELDS if flags & bit
    )


@dataclass(frozen=True)
class SmsHeader:
    """SMS transport header of one datagram; optional fields are None when absent."""

    version: int
    header_length: int
    payload_length: int
    app_protocol: int
    flags: int
    crc: int
    message_counter: int | None = None
    client_id: int | None = None
    data_id: int | None = None
    segmentation: int | None = None


def _need(
    payload: bytes | bytearray | memoryview, offset: int, size: int, where: str, what: str
) -> None:
    """A :class:`DecodeError` starting ``where:`` unless the ``size``-byte ``what`` at
    ``offset`` lies inside ``payload``."""
    if len(payload) < offset + size:
        raise DecodeError(
            f"{where}: payload of {len(payload)} bytes ends before the "
            f"{size}-byte {what} at offset {offset}"
        )


def _check_range(name: str, value: int, lo: int, hi: int) -> None:
    if not lo <= value <= hi:
        raise EncodeError(f"{name} {value!r} does not fit its field; use {lo}..{hi}")


def encode_sms_header(
    payload_length: int,
    app_protocol: int,
    *,
    message_counter: int | None = 0,
    client_id: int | None = 1,
    data_id: int | None = None,
    segmentation: int | None = None,
    no_payload_crc: bool = True,
    version: int = 1,
) -> bytes:
    """Transport header bytes (CRC included) for a payload of ``payload_length`` bytes.

    An optional field is written (and its flag set) when its value is not None.
    """
    _check_range("payload_length", payload_length, 0, 0xFFFF)
    _check_range("app_protocol", app_protocol, 0, 0xFF)
    _check_range("version", version, 0, 0xFF)
    flags = int(TransportFlag.NO_PAYLOAD_CRC) if no_payload_crc else 0
    values = {
        "message_counter": message_counter,
        "client_id": client_id,
        "data_id": data_id,
        "segmentation": segmentation,
    }
    optional = b""
    for name, bit, fmt in _OPTIONAL_FIELDS:
        value = values[name]
        if value is not None:
            _check_range(name, value, 0, (1 << (8 * struct.calcsize(fmt))) - 1)
            flags |= bit
            optional += struct.pack(fmt, value)
    h = MIN_TRANSPORT_HEADER + len(optional)
    head = struct.pack(">BBBHBI", START_BYTE, version, h, payload_length, app_protocol, flags)
    head += optional
    return head + struct.pack(">H", crc16_ccitt_false(head))


def parse_sms_header(datagram: bytes | bytearray | memoryview) -> SmsHeader:
    """Parse and check the transport header of one datagram.

    Raises :class:`DecodeError` whose message starts with the bad-datagram reason the
    assembler counts: ``start_byte``, ``header_length``, ``length`` or ``crc``.
    """
    buf = bytes(datagram)
    if buf and buf[0] != START_BYTE:
        raise DecodeError(
            f"start_byte: first byte is {buf[0]:#04x}, an SMS datagram starts with 0x7e"
        )
    if len(buf) < MIN_TRANSPORT_HEADER:
        raise DecodeError(
            f"length: datagram of {len(buf)} bytes is shorter than the "
            f"{MIN_TRANSPORT_HEADER}-byte minimal transport header"
        )
    version, h, payload_length, app, flags = struct.unpack_from(">BBHBI", buf, 1)
    expected = transport_header_length(flags)
    if h != expected:
        raise DecodeError(
            f"header_length: header length byte is {h!r} but flags {flags:#010x} imply {expected}"
        )
    if len(buf) < h + payload_length:
        raise DecodeError(
            f"length: datagram of {len(buf)} bytes is shorter than header {h} + payload {payload_length}"
        )
    (crc,) = struct.unpack_from(">H", buf, h - 2)
    computed = crc16_ccitt_false(buf[: h - 2])
    if crc != computed:
        raise DecodeError(
            f"crc: header CRC is {crc:#06x} but bytes [0, {h - 2}) give {computed:#06x}"
        )
    pos = 10
    fields: dict[str, int] = {}
    for name, bit, fmt in _OPTIONAL_FIELDS:
        if flags & bit:
            (fields[name],) = struct.unpack_from(fmt, buf, pos)
            pos += struct.calcsize(fmt)
    return SmsHeader(
        version=version,
        header_length=h,
        payload_length=payload_length,
        app_protocol=app,
        flags=flags,
        crc=crc,
        **fields,
    )


def looks_like_sms(payload: bytes | bytearray | memoryview) -> bool:
    """True when ``payload`` is a plausible SMS datagram: start byte 0x7E, version
    1..15, header length matching the flags, long enough for header + payload, and a
    valid header CRC.  For content-based stream detection; never raises."""
    buf = bytes(payload[:32]) if len(payload) > 32 else bytes(payload)
    if len(buf) < MIN_TRANSPORT_HEADER or buf[0] != START_BYTE or not 1 <= buf[1] <= 15:
        return False
    h, payload_length = buf[2], (buf[3] << 8) | buf[4]
    flags = int.from_bytes(buf[6:10], "big")
    if h != transport_header_length(flags) or len(payload) < h + payload_length:
        return False
    return int.from_bytes(buf[h - 2 : h], "big") == crc16_ccitt_false(buf[: h - 2])


@dataclass(frozen=True)
class DebugHeader:
    """Debug header (8 bytes, big-endian) at the start of an application protocol 5
    payload: ``flags`` is a :class:`DebugFlag` value."""

    frame_counter: int
    flags: int
    frame_delay: int = 0


def parse_debug_header(payload: bytes | bytearray | memoryview, offset: int = 0) -> DebugHeader:
    _need(payload, offset, DEBUG_HEADER_SIZE, "debug header", "debug header")
    frame_counter, flags, delay = struct.unpack_from(">IBB", payload, offset)
    return DebugHeader(frame_counter, flags, delay)


def encode_debug_header(header: DebugHeader) -> bytes:
    _check_range("frame_counter", header.frame_counter, 0, 0xFFFFFFFF)
    _check_range("debug flags", header.flags, 0, 0xFF)
    _check_range("frame_delay", header.frame_delay, 0, 0xFF)
    return struct.pack(">IBBxx", header.frame_counter, header.flags, header.frame_delay)


_PORT_FMT = ">IhhQIBBBB"


@dataclass(frozen=True)
class PortHeader:
    """Generic port header (24 bytes, big-endian).  ``timestamp`` is the sensor clock
    (2^-32 s ticks in the public capture); ``body_endianness`` 1 big, 2 little."""

    port_id: int
    interface_major: int = 1
    interface_minor: int = 0
    timestamp: int = 0
    port_size: int = 0
    body_endianness: int = 1
    port_index: int = 0
    header_major: int = 1
    header_minor: int = 0

    @property
    def little_endian(self) -> bool:
        return self.body_endianness == 2


def parse_port_header(payload: bytes | bytearray | memoryview, offset: int = 0) -> PortHeader:
    """Parse a port header; the endianness byte must be 1 (big) or 2 (little)."""
    _need(payload, offset, PORT_HEADER_SIZE, "port header", "port header")
    header = PortHeader(*struct.unpack_from(_PORT_FMT, payload, offset))
    if header.body_endianness not in (1, 2):
        raise DecodeError(
            f"port header: body endianness byte is {header.body_endianness!r}; "
            "expected 1 (big) or 2 (little)"
        )
    return header


def _pack_fields(fmt: str, what: str, header: PortHeader | CubeHeader) -> bytes:
    """The fields of ``header`` in declaration order, which is their wire order, packed
    with ``fmt``."""
    try:
        return struct.pack(fmt, *dataclasses.astuple(header))
    except struct.error as exc:
        raise EncodeError(f"{what} {header!r} does not fit its fields: {exc}") from None


def encode_port_header(header: PortHeader) -> bytes:
    _check_range("port_id", header.port_id, 0, 0xFFFFFFFF)
    _check_range("timestamp", header.timestamp, 0, 2**64 - 1)
    _check_range("port_size", header.port_size, 0, 0xFFFFFFFF)
    if header.body_endianness not in (1, 2):
        raise EncodeError(f"body_endianness {header.body_endianness!r}: use 1 (big) or 2 (little)")
    return _pack_fields(_PORT_FMT, "port header", header)


_CUBE_FMT = "iiiiiihhhbbbb5xb"


@dataclass(frozen=True)
class CubeHeader:
    """Cube header (40 bytes, body byte order).  Offsets and strides are in bytes;
    the volume is ``n_chirp * n_range * n_rx * n_doppler`` elements."""

    imag_offset: int
    real_offset: int
    range_stride: int
    doppler_stride: int
    rx_stride: int
    chirp_stride: int
    n_range: int
    first_range_gate: int
    n_doppler: int
    n_rx: int
    n_chirp: int
    element_size: int = 4
    element_type: int = 0
    padding_bytes: int = 0

    @property
    def n_elements(self) -> int:
        return self.n_chirp * self.n_range * self.n_rx * self.n_doppler

    @property
    def volume_bytes(self) -> int:
        return self.n_elements * self.element_size

    def problem(self) -> str | None:
        """Why this header cannot describe a complex int16 cube, or None."""
        dims = {
            "n_range": self.n_range,
            "n_doppler": self.n_doppler,
            "n_rx": self.n_rx,
            "n_chirp": self.n_chirp,
        }
        for name, value in dims.items():
            if value <= 0:
                return f"cube header: {name} is {value!r}, must be > 0"
        if self.element_size != 4:
            return (
                f"cube header: element size is {self.element_size!r}; rdbev reads complex int16 (4)"
            )
        if self.padding_bytes < 0:
            return f"cube header: padding is {self.padding_bytes!r} bytes, must be >= 0"
        return None


def parse_cube_header(
    payload: bytes | bytearray | memoryview, offset: int = 0, *, little_endian: bool = False
) -> CubeHeader:
    _need(payload, offset, CUBE_HEADER_SIZE, "cube header", "cube header")
    fmt = ("<" if little_endian else ">") + _CUBE_FMT
    return CubeHeader(*struct.unpack_from(fmt, payload, offset))


def encode_cube_header(header: CubeHeader, *, little_endian: bool = False) -> bytes:
    fmt = ("<" if little_endian else ">") + _CUBE_FMT
    return _pack_fields(fmt, "cube header", header)


def parse_bin_properties(
    payload: bytes | bytearray | memoryview, offset: int = 0, *, little_endian: bool = False
) -> BinProperties:
    """Footer bin properties: speed per bin, range per bin, bins per speed (3 x f32)."""
    _need(payload, offset, FOOTER_BODY_SIZE, "footer", "bin properties")
    speed, rng, bins = struct.unpack_from(("<" if little_endian else ">") + "fff", payload, offset)
    return BinProperties(speed_per_bin_mps=speed, range_per_bin_m=rng, bins_per_speed=bins)


def encode_bin_properties(props: BinProperties, *, little_endian: bool = False) -> bytes:
    return struct.pack(
        ("<" if little_endian else ">") + "fff",
        props.speed_per_bin_mps,
        props.range_per_bin_m,
        props.bins_per_speed,
    )
