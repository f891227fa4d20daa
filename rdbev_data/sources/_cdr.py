"""``ethernet_msgs/msg/Packet`` and ``Packets`` by byte offset: bulk decoding and encoding.

The generic rosbags deserializer builds a Python object per message (and a numpy array
per payload); for radar datagrams (about 21,000 per second of recording) the readers
instead hand whole buffers of serialized messages to :func:`parse_packet_messages`,
which walks the fields by offset and returns payload offsets.  CDR alignment is
relative to the end of the 4-byte encapsulation header; ROS 1 serialization (rosbag1)
has no alignment, a ``seq`` field in the header and strings without a NUL.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numba
import numpy as np

from rdbev_data.errors import DecodeError

__all__ = [
    "DEFAULT_RECEIVER_IP",
    "DEFAULT_SENDER_IP",
    "encode_packet_cdr",
    "encode_packets_cdr",
    "parse_packet_messages",
]

DEFAULT_SENDER_IP = (192, 168, 11, 11)  # Smartmicro factory default sensor address
DEFAULT_RECEIVER_IP = (192, 168, 11, 17)
DEFAULT_PORT = 55555
_MIN_PACKET_BYTES = 24  # smallest serialized Packet (empty frame_id and payload)


@numba.njit(cache=True, nogil=True)
def _u32(buf: np.ndarray, p: int, le: bool) -> int:
    if le:
        return int(
            np.int64(buf[p])
            | (np.int64(buf[p + 1]) << 8)
            | (np.int64(buf[p + 2]) << 16)
            | (np.int64(buf[p + 3]) << 24)
        )
    return int(
        (np.int64(buf[p]) << 24)
        | (np.int64(buf[p + 1]) << 16)
        | (np.int64(buf[p + 2]) << 8)
        | np.int64(buf[p + 3])
    )


@numba.njit(cache=True, nogil=True)
def _u16(buf: np.ndarray, p: int, le: bool) -> int:
    if le:
        return int(np.int64(buf[p]) | (np.int64(buf[p + 1]) << 8))
    return int((np.int64(buf[p]) << 8) | np.int64(buf[p + 1]))


@numba.njit(cache=True, nogil=True)
def _align(p: int, origin: int, n: int, ros1: bool) -> int:
    if ros1:
        return int(p)
    return int(origin + ((p - origin + n - 1) // n) * n)


@numba.njit(cache=True, nogil=True)
def _packet(
    buf: np.ndarray, p: int, origin: int, end: int, le: bool, ros1: bool
) -> tuple[int, int, int, int, int]:
    """One Packet from ``p``: (next position or -1, payload offset, payload length,
    receiver port, header stamp ns)."""
    bad = (-1, 0, 0, 0, 0)
    if ros1:
        if p + 12 > end:
            return bad
        sec = _u32(buf, p + 4, le)
        nsec = _u32(buf, p + 8, le)
        p += 12
    else:
        p = _align(p, origin, 4, ros1)
        if p + 8 > end:
            return bad
        sec = _u32(buf, p, le)
        if sec >= 2147483648:
            sec -= 4294967296
        nsec = _u32(buf, p + 4, le)
        p += 8
    if p + 4 > end:
        return bad
    slen = _u32(buf, p, le)
    p += 4
    if slen > end - p:
        return bad
    p += slen + 4  # frame_id, sender_ip
    p = _align(p, origin, 2, ros1) + 2  # sender_port
    p += 4  # receiver_ip
    p = _align(p, origin, 2, ros1)
    if p + 2 > end:
        return bad
    port = _u16(buf, p, le)
    p = _align(p + 2, origin, 4, ros1)
    if p + 4 > end:
        return bad
    plen = _u32(buf, p, le)
    p += 4
    if plen > end - p:
        return bad
    return p + plen, p, plen, port, sec * 1_000_000_000 + nsec


@numba.njit(cache=True, nogil=True)
def parse_packet_messages(
    buf: np.ndarray, msg_off: np.ndarray, msg_len: np.ndarray, burst: bool, ros1: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Payloads of serialized Packet (``burst`` False) or Packets messages.

    Message i is ``buf[msg_off[i] : msg_off[i] + msg_len[i]]``, CDR with encapsulation
    header (``ros1`` False) or ROS 1.  Returns ``(payload_off, payload_len, receiver_port,
    stamp_ns, msg_index, msg_ok)``: int64 per packet except ``receiver_port`` int32 and
    ``msg_ok`` bool per message (False = malformed, none of its packets returned).
    """
    n_msg = msg_off.shape[0]
    counts = np.zeros(n_msg, np.int64)
    ok = np.ones(n_msg, np.bool_)
    for i in range(n_msg):
        o = msg_off[i]
        e = o + msg_len[i]
        start = o if ros1 else o + 4
        if not ros1 and (msg_len[i] < 4 or buf[o] != 0 or buf[o + 1] > 1):
            ok[i] = False
            continue
        if burst:
            if start + 4 > e:
                ok[i] = False
                continue
            c = _u32(buf, start, ros1 or buf[o + 1] == 1)
            if c * _MIN_PACKET_BYTES > e - start:
                ok[i] = False
                continue
            counts[i] = c
        else:
            counts[i] = 1
    total = counts.sum()
    pay_off = np.empty(total, np.int64)
    pay_len = np.empty(total, np.int64)
    port = np.empty(total, np.int32)
    stamp = np.empty(total, np.int64)
    index = np.empty(total, np.int64)
    k = 0
    for i in range(n_msg):
        if not ok[i]:
            continue
        o = msg_off[i]
        e = o + msg_len[i]
        le = True if ros1 else buf[o + 1] == 1
        origin = o if ros1 else o + 4
        p = origin + 4 if burst else origin
        k0 = k
        for _ in range(counts[i]):
            p, a, ln, rp, st = _packet(buf, p, origin, e, le, ros1)
            if p < 0:
                ok[i] = False
                k = k0
                break
            pay_off[k] = a
            pay_len[k] = ln
            port[k] = rp
            stamp[k] = st
            index[k] = i
            k += 1
    return pay_off[:k], pay_len[:k], port[:k], stamp[:k], index[:k], ok


def _parse_ip(ip: Sequence[int], what: str) -> bytes:
    if len(ip) != 4 or any(not 0 <= int(b) <= 255 for b in ip):
        raise ValueError(f"{what} must be 4 bytes like (192, 168, 11, 11), got {ip!r}")
    return bytes(int(b) for b in ip)


def _parse_port(port: int, what: str) -> int:
    if not isinstance(port, int) or not 0 <= port <= 65535:
        raise ValueError(f"{what} must be an int in [0, 65535], got {port!r}")
    return port


def _stamp(stamp_ns: int) -> tuple[int, int]:
    if not isinstance(stamp_ns, (int, np.integer)) or not 0 <= stamp_ns < (2**31) * 10**9:
        raise ValueError(f"stamp_ns must be an int in [0, 2**31 s), got {stamp_ns!r}")
    return divmod(int(stamp_ns), 1_000_000_000)


def _append_packet(
    out: bytearray,
    payload: bytes | memoryview,
    stamp_ns: int,
    sender_ip: bytes,
    sender_port: int,
    receiver_ip: bytes,
    receiver_port: int,
    frame_id: bytes,
) -> None:
    # Offsets are relative to the CDR origin, 4 bytes into ``out``.
    out += b"\0" * (-(len(out) - 4) % 4)
    sec, nsec = _stamp(stamp_ns)
    out += struct.pack("<iII", sec, nsec, len(frame_id)) + frame_id + sender_ip
    out += b"\0" * ((len(out) - 4) % 2)
    out += struct.pack("<H", sender_port) + receiver_ip
    out += b"\0" * ((len(out) - 4) % 2)
    out += struct.pack("<H", receiver_port)
    out += b"\0" * (-(len(out) - 4) % 4)
    out += struct.pack("<I", len(payload))
    out += payload


def _addressing(
    sender_port: int,
    receiver_port: int,
    frame_id: str,
    sender_ip: Sequence[int],
    receiver_ip: Sequence[int],
) -> tuple[bytes, int, bytes, int, bytes]:
    """The checked ``_append_packet`` arguments after the stamp: sender ip and port,
    receiver ip and port, NUL-terminated frame id."""
    return (
        _parse_ip(sender_ip, "sender_ip"),
        _parse_port(sender_port, "sender_port"),
        _parse_ip(receiver_ip, "receiver_ip"),
        _parse_port(receiver_port, "receiver_port"),
        frame_id.encode() + b"\0",
    )


def encode_packet_cdr(
    payload: bytes | memoryview,
    stamp_ns: int,
    sender_port: int = DEFAULT_PORT,
    receiver_port: int = DEFAULT_PORT,
    frame_id: str = "radar",
    *,
    sender_ip: Sequence[int] = DEFAULT_SENDER_IP,
    receiver_ip: Sequence[int] = DEFAULT_RECEIVER_IP,
) -> bytes:
    """CDR (little-endian) of an ``ethernet_msgs/msg/Packet`` carrying ``payload``."""
    out = bytearray(b"\x00\x01\x00\x00")
    _append_packet(
        out,
        payload,
        stamp_ns,
        *_addressing(sender_port, receiver_port, frame_id, sender_ip, receiver_ip),
    )
    return bytes(out)


def encode_packets_cdr(
    payloads: Sequence[bytes | memoryview],
    stamp_ns: int | Sequence[int],
    sender_port: int = DEFAULT_PORT,
    receiver_port: int = DEFAULT_PORT,
    frame_id: str = "radar",
    *,
    sender_ip: Sequence[int] = DEFAULT_SENDER_IP,
    receiver_ip: Sequence[int] = DEFAULT_RECEIVER_IP,
) -> bytes:
    """CDR of an ``ethernet_msgs/msg/Packets`` burst: one Packet per payload, stamped
    ``stamp_ns`` (one int for all, or one per payload)."""
    stamps = [stamp_ns] * len(payloads) if isinstance(stamp_ns, (int, np.integer)) else stamp_ns
    if len(stamps) != len(payloads):
        raise DecodeError(
            f"encode_packets_cdr got {len(payloads)} payloads but {len(stamps)} stamps; "
            "pass one stamp or one per payload"
        )
    addressing = _addressing(sender_port, receiver_port, frame_id, sender_ip, receiver_ip)
    out = bytearray(b"\x00\x01\x00\x00") + struct.pack("<I", len(payloads))
    for payload, st in zip(payloads, stamps, strict=True):
        _append_packet(out, payload, int(st), *addressing)
    return bytes(out)
