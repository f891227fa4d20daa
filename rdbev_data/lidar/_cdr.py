"""Minimal CDR (XCDR1, plain) reader and writer for the LiDAR messages.

Hand-written rather than rosbags' deserializer because decoding a point cloud only needs
the layout fields and the byte offset of ``data``: the points are then viewed in place,
with no per-message copy of the (megabyte-sized) payload into a Python object.

Layout rules (OMG CDR as used by ROS 2): a 4-byte encapsulation header (representation
id 0x0000 big-endian, 0x0001 little-endian), then the fields; each primitive is aligned
to its size relative to the end of the header; strings are a uint32 length counting the
terminating NUL, then the bytes; sequences are a uint32 count, then the elements.
"""

from __future__ import annotations

import struct

from ..errors import DecodeError

__all__ = ["CdrReader", "CdrWriter"]

_HEADER_BYTES = 4
_CDR_BE = b"\x00\x00"
_CDR_LE = b"\x00\x01"


class CdrReader:
    """A cursor over one CDR message; every read names the field it reads, so a short
    or malformed message raises :class:`DecodeError` saying which field and offset."""

    def __init__(self, buf: bytes | memoryview, what: str) -> None:
        self.buf = buf
        self.what = what
        if len(buf) < _HEADER_BYTES:
            raise DecodeError(
                f"{what}: message has {len(buf)} bytes, fewer than the 4-byte CDR header"
            )
        rep = bytes(buf[0:2])
        if rep == _CDR_LE:
            self.little_endian = True
        elif rep == _CDR_BE:
            self.little_endian = False
        else:
            raise DecodeError(
                f"{what}: CDR representation id {rep.hex()!r} at offset 0 is not plain CDR "
                "(expected '0001' little-endian or '0000' big-endian)"
            )
        order = "<" if self.little_endian else ">"
        self._u32 = struct.Struct(order + "I")
        self._i32 = struct.Struct(order + "i")
        self.pos = _HEADER_BYTES

    @property
    def remaining(self) -> int:
        return len(self.buf) - self.pos

    def align(self, size: int) -> None:
        self.pos += -(self.pos - _HEADER_BYTES) % size

    def need(self, nbytes: int, field: str) -> None:
        """Fail unless ``nbytes`` more bytes follow the cursor."""
        if nbytes > self.remaining:
            raise DecodeError(
                f"{self.what}: {field} at offset {self.pos} needs {nbytes} bytes but the "
                f"message ends after {self.remaining} (total {len(self.buf)}); "
                "the message is truncated or its layout is not the expected type"
            )

    def u8(self, field: str) -> int:
        self.need(1, field)
        value = self.buf[self.pos]
        self.pos += 1
        return int(value)

    def u32(self, field: str) -> int:
        return self._word(self._u32, field)

    def i32(self, field: str) -> int:
        return self._word(self._i32, field)

    def _word(self, word: struct.Struct, field: str) -> int:
        """One aligned 4-byte integer read with ``word``."""
        self.align(4)
        self.need(4, field)
        (value,) = word.unpack_from(self.buf, self.pos)
        self.pos += 4
        return int(value)

    def string(self, field: str) -> str:
        length = self.u32(f"{field} length")
        if length == 0:
            return ""  # some encoders write 0 for the empty string instead of 1 (the NUL)
        self.need(length, field)
        raw = bytes(self.buf[self.pos : self.pos + length - 1])
        self.pos += length
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise DecodeError(
                f"{self.what}: {field} at offset {self.pos - length} is not UTF-8: {raw[:40]!r}"
            ) from None

    def skip(self, nbytes: int, field: str) -> int:
        """Step over ``nbytes`` raw bytes; returns their start offset."""
        self.need(nbytes, field)
        start = self.pos
        self.pos += nbytes
        return start

    def sequence_length(self, field: str, min_element_bytes: int) -> int:
        """Read a sequence count and check that that many elements can fit in what is
        left, so a corrupt count fails here instead of in a huge allocation."""
        count = self.u32(f"{field} length")
        if count * min_element_bytes > self.remaining:
            raise DecodeError(
                f"{self.what}: {field} length {count!r} at offset {self.pos - 4} needs at "
                f"least {count * min_element_bytes} bytes but only {self.remaining} remain; "
                "the message is truncated or corrupt"
            )
        return count

    def stamp_ns(self, field: str) -> int:
        """A builtin_interfaces/Time as integer nanoseconds."""
        sec = self.i32(f"{field}.sec")
        nanosec = self.u32(f"{field}.nanosec")
        if nanosec >= 1_000_000_000:
            raise DecodeError(
                f"{self.what}: {field}.nanosec = {nanosec!r} at offset {self.pos - 4} "
                "is not below 1e9"
            )
        return sec * 1_000_000_000 + nanosec


class CdrWriter:
    """Little-endian CDR writer (the representation ROS 2 uses on x86 and ARM)."""

    def __init__(self) -> None:
        self.buf = bytearray(_CDR_LE + b"\x00\x00")

    def align(self, size: int) -> None:
        self.buf.extend(b"\x00" * (-(len(self.buf) - _HEADER_BYTES) % size))

    def u8(self, value: int) -> None:
        self.buf.append(value)

    def u32(self, value: int) -> None:
        self.align(4)
        self.buf.extend(struct.pack("<I", value))

    def i32(self, value: int) -> None:
        self.align(4)
        self.buf.extend(struct.pack("<i", value))

    def string(self, value: str) -> None:
        raw = value.encode("utf-8")
        self.u32(len(raw) + 1)
        self.buf.extend(raw + b"\x00")

    def raw(self, data: bytes | memoryview) -> None:
        self.buf.extend(data)

    def stamp_ns(self, stamp_ns: int) -> None:
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        self.i32(sec)
        self.u32(nanosec)

    def getvalue(self) -> bytes:
        return bytes(self.buf)
