"""Log writers for the simulator and tests: MCAP, rosbag2, rosbag1 and pcap.

Output is deterministic: identical calls give byte-identical files (no wall-clock time
is written; the MCAP header names the library without a version).  MCAP and rosbag2
embed ``ros2msg`` definitions of every stream's type, rosbag1 the ROS 1 definitions and
MD5 sums, so Foxglove and the ROS tools open the files without the message packages.
"""

from __future__ import annotations

import shutil
import struct
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from rdbev_data.errors import DecodeError

from ._base import Closeable, LogWriteError
from ._cdr import DEFAULT_RECEIVER_IP, DEFAULT_SENDER_IP
from ._typestore import get_ros1_typestore, get_typestore, message_definition

__all__ = ["WRITER_FORMATS", "LogWriter"]

WRITER_FORMATS = ("mcap", "rosbag2", "rosbag1", "pcap")
_MCAP_COMPRESSION = ("zstd", "lz4", "none")
_ROSBAG2_STORAGE = ("mcap", "sqlite3")
_SRC_MAC = bytes.fromhex("020000000001")  # locally administered, fixed for determinism
_DST_MAC = bytes.fromhex("020000000002")
_MAX_UDP_PAYLOAD = 65535 - 20 - 8


def _parse_time(time_ns: Any, limit: int = 2**63) -> int:
    if isinstance(time_ns, bool) or not isinstance(time_ns, (int, np.integer)):
        raise LogWriteError(f"time_ns must be an int, got {time_ns!r}")
    if not 0 <= time_ns < limit:
        raise LogWriteError(f"time_ns must be in [0, {limit}), got {time_ns!r}")
    return int(time_ns)


def ipv4_checksum(header: bytes) -> int:
    """RFC 791 header checksum (ones' complement of the ones' complement sum)."""
    total = sum(struct.unpack(f">{len(header) // 2}H", header))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return ~total & 0xFFFF


class _Pcap:
    def __init__(self, path: Path) -> None:
        self._f: BinaryIO = path.open("wb")
        # nanosecond magic, version 2.4, UTC, snaplen 262144, Ethernet
        self._f.write(struct.pack("<IHHiIII", 0xA1B23C4D, 2, 4, 0, 0, 262144, 1))
        self._ident = 0

    def datagram(self, time_ns: int, dst_port: int, src_port: int, payload: bytes) -> None:
        n = len(payload)
        ip = bytearray(
            struct.pack(
                ">BBHHHBBH4s4s",
                0x45,
                0,
                20 + 8 + n,
                self._ident,
                0x4000,  # don't fragment
                64,
                17,
                0,
                bytes(DEFAULT_SENDER_IP),
                bytes(DEFAULT_RECEIVER_IP),
            )
        )
        ip[10:12] = struct.pack(">H", ipv4_checksum(bytes(ip)))
        self._ident = (self._ident + 1) & 0xFFFF
        frame = b"".join(
            (
                _DST_MAC,
                _SRC_MAC,
                b"\x08\x00",
                ip,
                struct.pack(">HHHH", src_port, dst_port, 8 + n, 0),
                payload,
            )
        )
        sec, nsec = divmod(time_ns, 1_000_000_000)
        self._f.write(struct.pack("<IIII", sec, nsec, len(frame), len(frame)))
        self._f.write(frame)

    def close(self) -> None:
        self._f.close()


class _Mcap:
    def __init__(self, path: Path, compression: str) -> None:
        from mcap.writer import CompressionType, Writer

        self._f = path.open("wb")
        kind = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }
        self._w = Writer(self._f, compression=kind[compression], chunk_size=4 << 20)
        self._w.start(profile="ros2", library="rdbev-data")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}

    def add(self, name: str, msgtype: str) -> None:
        if msgtype not in self._schemas:
            text = message_definition(msgtype)
            self._schemas[msgtype] = self._w.register_schema(msgtype, "ros2msg", text.encode())
        cid = self._w.register_channel(name, "cdr", self._schemas[msgtype])
        self._channels[name] = cid
        self._seq[cid] = 0

    def write(self, name: str, time_ns: int, data: bytes) -> None:
        cid = self._channels[name]
        self._w.add_message(cid, time_ns, data, time_ns, self._seq[cid])
        self._seq[cid] = (self._seq[cid] + 1) & 0xFFFFFFFF

    def close(self) -> None:
        self._w.finish()
        self._f.close()


class _Rosbag2:
    def __init__(self, path: Path, storage: str) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self._w = Writer(path, version=9, storage_plugin=plugin)
        self._w.open()
        self._conns: dict[str, Any] = {}

    def add(self, name: str, msgtype: str) -> None:
        self._conns[name] = self._w.add_connection(name, msgtype, typestore=get_typestore())

    def write(self, name: str, time_ns: int, data: bytes) -> None:
        self._w.write(self._conns[name], time_ns, data)

    def close(self) -> None:
        self._w.close()


class _Rosbag1:
    def __init__(self, path: Path) -> None:
        from rosbags.rosbag1 import Writer

        self._w = Writer(path)
        self._w.open()
        self._conns: dict[str, tuple[Any, str]] = {}

    def add(self, name: str, msgtype: str) -> None:
        ros1 = get_ros1_typestore()
        if msgtype in ros1.fielddefs:
            msgdef, md5 = ros1.generate_msgdef(msgtype)
        else:
            msgdef, md5 = get_typestore().generate_msgdef(msgtype, ros_version=1)
        self._conns[name] = (
            self._w.add_connection(name, msgtype, msgdef=msgdef, md5sum=md5),
            msgtype,
        )

    def write(self, name: str, time_ns: int, data: bytes) -> None:
        conn, msgtype = self._conns[name]
        try:
            ros1 = get_typestore().cdr_to_ros1(data, msgtype)
        except Exception as exc:  # SerdeError, struct.error from generated code
            raise LogWriteError(
                f"cannot convert {len(data)} CDR bytes of {msgtype!r} on {name!r} to ROS 1: "
                f"{exc}; pass little-endian CDR of that type"
            ) from exc
        self._w.write(conn, time_ns, ros1)

    def close(self) -> None:
        self._w.close()


class LogWriter(Closeable):
    """Write a log: ``LogWriter(path, "mcap" | "rosbag2" | "rosbag1" | "pcap")``.

    Bag/MCAP formats: :meth:`add_stream` then :meth:`write` CDR bytes of a ROS 2
    message (rosbag1 converts to ROS 1).  pcap: :meth:`write_datagram` (Ethernet/IPv4/UDP
    framing, nanosecond timestamps).  ``storage`` picks the rosbag2 storage plugin
    (``"mcap"`` or ``"sqlite3"``; ``path`` is then the bag directory), ``compression``
    the MCAP chunk compression.  An existing ``path`` is replaced only with
    ``overwrite=True`` (a directory only when it is a ROS 2 bag).
    """

    def __init__(
        self,
        path: str | Path,
        format: str,
        *,
        storage: str = "mcap",
        compression: str = "zstd",
        overwrite: bool = False,
    ) -> None:
        if format not in WRITER_FORMATS:
            raise LogWriteError(
                f"log format {format!r} cannot be written; use one of {WRITER_FORMATS!r}"
            )
        if storage not in _ROSBAG2_STORAGE:
            raise LogWriteError(
                f"rosbag2 storage {storage!r} is not supported; use one of {_ROSBAG2_STORAGE!r}"
            )
        if compression not in _MCAP_COMPRESSION:
            raise LogWriteError(
                f"MCAP compression {compression!r} is not supported; use one of {_MCAP_COMPRESSION!r}"
            )
        self.path = Path(path)
        self.format = format
        self._clear(overwrite)
        self._streams: dict[str, str] = {}
        self._closed = False
        self._backend: _Pcap | _Mcap | _Rosbag2 | _Rosbag1
        if format == "pcap":
            self._backend = _Pcap(self.path)
        elif format == "mcap":
            self._backend = _Mcap(self.path, compression)
        elif format == "rosbag2":
            self._backend = _Rosbag2(self.path, storage)
        else:
            self._backend = _Rosbag1(self.path)

    def _clear(self, overwrite: bool) -> None:
        if not self.path.exists():
            return
        if not overwrite:
            raise LogWriteError(f"{str(self.path)!r} exists; pass overwrite=True to replace it")
        if self.path.is_dir():
            if not (self.path / "metadata.yaml").is_file():
                raise LogWriteError(
                    f"{str(self.path)!r} is a folder but not a ROS 2 bag; refusing to delete it"
                )
            shutil.rmtree(self.path)
        else:
            self.path.unlink()

    def _check_open(self) -> None:
        if self._closed:
            raise LogWriteError(f"{str(self.path)!r}: the writer is closed")

    def add_stream(self, name: str, msgtype: str) -> None:
        """Declare topic ``name`` carrying ``msgtype`` (a type of :func:`get_typestore`)."""
        self._check_open()
        if isinstance(self._backend, _Pcap):
            raise LogWriteError("pcap has no named streams; use write_datagram()")
        if not name or not isinstance(name, str):
            raise LogWriteError(f"stream name must be a non-empty str, got {name!r}")
        if name in self._streams:
            raise LogWriteError(f"stream {name!r} was already added (as {self._streams[name]!r})")
        try:
            message_definition(msgtype)
        except DecodeError as exc:
            raise LogWriteError(str(exc)) from exc
        self._backend.add(name, msgtype)
        self._streams[name] = msgtype

    def write(self, name: str, time_ns: int, cdr_bytes: bytes | memoryview) -> None:
        """Write one message (CDR bytes of its ROS 2 type) logged at ``time_ns``."""
        self._check_open()
        if isinstance(self._backend, _Pcap):
            raise LogWriteError("pcap holds datagrams only; use write_datagram()")
        if name not in self._streams:
            raise LogWriteError(
                f"unknown stream {name!r}; call add_stream({name!r}, msgtype) first"
            )
        self._backend.write(name, _parse_time(time_ns), bytes(cdr_bytes))

    def write_datagram(
        self,
        time_ns: int,
        udp_port: int,
        payload: bytes | memoryview,
        *,
        sender_port: int | None = None,
    ) -> None:
        """Write one UDP datagram to ``udp_port`` (pcap only) received at ``time_ns``."""
        self._check_open()
        if not isinstance(self._backend, _Pcap):
            raise LogWriteError(f"write_datagram() is for pcap; {self.format!r} takes write()")
        for what, port in (("udp_port", udp_port), ("sender_port", sender_port)):
            if port is not None and (not isinstance(port, int) or not 0 <= port <= 65535):
                raise LogWriteError(f"{what} must be an int in [0, 65535], got {port!r}")
        if len(payload) > _MAX_UDP_PAYLOAD:
            raise LogWriteError(
                f"UDP payload of {len(payload)} bytes exceeds {_MAX_UDP_PAYLOAD}; split it"
            )
        self._backend.datagram(
            _parse_time(time_ns, 2**32 * 10**9),
            udp_port,
            udp_port if sender_port is None else sender_port,
            bytes(payload),
        )

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._backend.close()
