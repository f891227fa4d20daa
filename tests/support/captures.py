"""Builders of small capture files and plain-Python reference parsers for the tests.

The references are written independently of the numba kernels (struct, one packet at a
time) so the tests compare two implementations, not one with itself.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field


def ipv4_checksum(header: bytes) -> int:
    total = sum(struct.unpack(f">{len(header) // 2}H", header))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return ~total & 0xFFFF


def udp_frame(
    payload: bytes,
    dst_port: int,
    *,
    src_port: int = 4000,
    vlans: int = 0,
    proto: int = 17,
    ethertype: int = 0x0800,
    frag: int = 0,
    link: str = "ethernet",
    ihl_words: int = 5,
) -> bytes:
    """One frame carrying an IPv4/UDP datagram (or something else, for skip tests)."""
    options = b"\x01" * (4 * (ihl_words - 5))
    udp = struct.pack(">HHHH", src_port, dst_port, 8 + len(payload), 0) + payload
    ip = bytearray(
        struct.pack(
            ">BBHHHBBH4s4s",
            0x40 | ihl_words,
            0,
            4 * ihl_words + len(udp),
            7,
            frag,
            64,
            proto,
            0,
            b"\xc0\xa8\x0b\x0b",
            b"\xc0\xa8\x0b\x11",
        )
        + options
    )
    ip[10:12] = struct.pack(">H", ipv4_checksum(bytes(ip)))
    packet = bytes(ip) + udp
    if link == "raw":
        return packet
    if link == "sll":
        return struct.pack(">HHH8sH", 0, 1, 6, b"\x02" * 8, ethertype) + packet
    tags = b"".join(struct.pack(">HH", 0x8100, 100 + k) for k in range(vlans))
    return (
        b"\x02\x00\x00\x00\x00\x02"
        + b"\x02\x00\x00\x00\x00\x01"
        + tags
        + struct.pack(">H", ethertype)
        + packet
    )


def build_pcap(
    records: list[tuple[int, bytes]],
    *,
    big: bool = False,
    nanos: bool = True,
    linktype: int = 1,
    snaplen: int = 262144,
    orig_extra: int = 0,
) -> bytes:
    o = ">" if big else "<"
    magic = 0xA1B23C4D if nanos else 0xA1B2C3D4
    out = [struct.pack(o + "IHHiIII", magic, 2, 4, 0, 0, snaplen, linktype)]
    for time_ns, frame in records:
        sec, rem = divmod(time_ns, 1_000_000_000)
        frac = rem if nanos else rem // 1000
        out.append(struct.pack(o + "IIII", sec, frac, len(frame), len(frame) + orig_extra))
        out.append(frame)
    return b"".join(out)


def _pad4(b: bytes) -> bytes:
    return b + b"\0" * (-len(b) % 4)


def _block(o: str, btype: int, body: bytes) -> bytes:
    body = _pad4(body)
    n = 12 + len(body)
    return struct.pack(o + "II", btype, n) + body + struct.pack(o + "I", n)


def _option(o: str, code: int, value: bytes) -> bytes:
    return struct.pack(o + "HH", code, len(value)) + _pad4(value)


@dataclass
class Section:
    """A pcapng section: ``interfaces`` are (linktype, tsresol byte or None, tsoffset s),
    ``blocks`` are ("epb"|"opb", iface, ts_units, frame) / ("spb", frame) / ("nrb",)."""

    big: bool = False
    interfaces: list[tuple[int, int | None, int]] = field(default_factory=list)
    blocks: list[tuple] = field(default_factory=list)
    snaplen: int = 0


def build_pcapng(sections: list[Section]) -> bytes:
    out = []
    for s in sections:
        o = ">" if s.big else "<"
        shb_body = (
            struct.pack(o + "IHHq", 0x1A2B3C4D, 1, 0, -1)
            + _option(o, 4, b"rdbev tests")
            + _option(o, 0, b"")
        )
        out.append(_block(o, 0x0A0D0D0A, shb_body))
        for link, tsresol, tsoffset in s.interfaces:
            opts = b""
            if tsresol is not None:
                opts += _option(o, 9, bytes([tsresol]))
            if tsoffset:
                opts += _option(o, 14, struct.pack(o + "q", tsoffset))
            opts += _option(o, 2, b"eth0") + _option(o, 0, b"")
            out.append(_block(o, 1, struct.pack(o + "HHI", link, 0, s.snaplen) + opts))
        for blk in s.blocks:
            kind = blk[0]
            if kind == "epb":
                _, iface, ts, frame = blk
                body = struct.pack(
                    o + "IIIII", iface, ts >> 32, ts & 0xFFFFFFFF, len(frame), len(frame)
                )
                out.append(
                    _block(o, 6, body + _pad4(frame) + _option(o, 1, b"c") + _option(o, 0, b""))
                )
            elif kind == "opb":
                _, iface, ts, frame = blk
                body = struct.pack(
                    o + "HHIIII", iface, 0, ts >> 32, ts & 0xFFFFFFFF, len(frame), len(frame)
                )
                out.append(_block(o, 2, body + frame))
            elif kind == "spb":
                out.append(_block(o, 3, struct.pack(o + "I", len(blk[1])) + blk[1]))
            elif kind == "nrb":
                out.append(_block(o, 4, struct.pack(o + "HH", 0, 0)))
    return b"".join(out)


# -- references ------------------------------------------------------------------------


def ref_pcap_records(data: bytes) -> tuple[list[tuple[int, int, int]], int | None]:
    """(time_ns, frame offset, frame length) per complete record, and the offset of an
    incomplete trailing record (None when the file ends cleanly)."""
    magic = struct.unpack("<I", data[:4])[0]
    big = magic in (0xD4C3B2A1, 0x4D3CB2A1)
    nanos = magic in (0xA1B23C4D, 0x4D3CB2A1)
    o = ">" if big else "<"
    pos, out = 24, []
    while pos < len(data):
        if pos + 16 > len(data):
            return out, pos
        sec, frac, incl, _ = struct.unpack(o + "IIII", data[pos : pos + 16])
        if pos + 16 + incl > len(data):
            return out, pos
        out.append((sec * 10**9 + frac * (1 if nanos else 1000), pos + 16, incl))
        pos += 16 + incl
    return out, None


@dataclass(frozen=True)
class Unit:
    """Bytes ``[start, end)`` of a log that a reader can only take whole, carrying
    ``messages`` messages (datagrams of a capture, Message records of an MCAP)."""

    start: int
    end: int
    messages: int = 0


def ref_pcap_units(data: bytes) -> list[Unit]:
    """The global header and each record of a whole classic pcap."""
    records, stop = ref_pcap_records(data)
    assert stop is None, "the reference walks whole files"
    return [Unit(0, 24), *(Unit(off - 16, off + n, 1) for _, off, n in records)]


def ref_pcapng_units(data: bytes) -> list[Unit]:
    """Each block of a whole pcapng; EPB, SPB and obsolete PB blocks carry a packet."""
    out, pos, order = [], 0, "<"
    while pos < len(data):
        if data[pos : pos + 4] == b"\x0a\x0d\x0d\x0a":
            order = ">" if data[pos + 8 : pos + 12] == b"\x1a\x2b\x3c\x4d" else "<"
        btype, blen = struct.unpack(order + "II", data[pos : pos + 8])
        out.append(Unit(pos, pos + blen, int(btype in (2, 3, 6))))
        pos += blen
    return out


def ref_mcap_units(data: bytes) -> list[Unit]:
    """The magic and each top-level record of a whole MCAP, except that an uncompressed
    chunk is its header (up to its first record) followed by the records inside it: a
    reader can take those one by one, a compressed chunk only whole."""
    import lz4.frame
    import zstandard

    def records(buf: bytes, base: int) -> list[tuple[int, int, int, int]]:
        """(op, start, body start, end) of each record of ``buf``, offsets plus ``base``."""
        out, pos = [], 0
        while pos < len(buf):
            op, length = struct.unpack_from("<BQ", buf, pos)
            out.append((op, base + pos, base + pos + 9, base + pos + 9 + length))
            pos += 9 + length
        assert pos == len(buf), "the reference walks whole files"
        return out

    units = [Unit(0, 8)]
    for op, start, body, end in records(data[8 : len(data) - 8], 8):
        if op != 0x06:
            units.append(Unit(start, end, int(op == 0x05)))
            continue
        (size,) = struct.unpack_from("<Q", data, body + 16)
        (clen,) = struct.unpack_from("<I", data, body + 28)
        compression = data[body + 32 : body + 32 + clen].decode()
        first = body + 32 + clen + 8
        inner = data[first:end]
        if compression == "":
            units.append(Unit(start, first))
            units += [Unit(a, e, int(o == 0x05)) for o, a, _, e in records(inner, first)]
            continue
        if compression == "lz4":
            inner = lz4.frame.decompress(inner)
        else:
            assert compression == "zstd", compression
            inner = zstandard.ZstdDecompressor().decompress(inner, max_output_size=size)
        units.append(Unit(start, end, sum(o == 0x05 for o, *_ in records(inner, 0))))
    return units


def check_cut_report(units: list[Unit], cut: int, truncated_at: int | None, got: int) -> None:
    """What a reader says of a log cut at byte ``cut`` (units: :func:`ref_mcap_units`
    and kin, of the whole log) after delivering ``got`` messages: where it stopped lies
    at or before the cut and no earlier than the last unit complete before it, and every
    message before that offset was delivered.  It may say nothing only where the cut
    leaves every unit whole or every message of the log before it."""
    complete = [u for u in units if u.end <= cut]
    whole = sum(u.messages for u in complete)
    assert got <= whole, f"cut at {cut}: {got} messages delivered, {whole} lie before the cut"
    if truncated_at is None:
        on_boundary = cut in {u.end for u in units}
        assert on_boundary or whole == sum(u.messages for u in units), (
            f"cut at {cut} inside a unit, not reported"
        )
        assert got == whole, f"cut at {cut}: {got} of the {whole} messages before it delivered"
        return
    last = max((u.start for u in complete), default=0)
    assert last <= truncated_at <= cut, (
        f"cut at {cut}: reported stop at byte {truncated_at}, expected one in [{last}, {cut}]"
    )
    before = sum(u.messages for u in units if u.end <= truncated_at)
    assert got >= before, (
        f"cut at {cut}, stopped at {truncated_at}: {before} messages lie before it, {got} delivered"
    )


def ref_udp(frame: bytes, linktype: int = 1) -> tuple[str, int, bytes]:
    """(status name, dst port, payload) of one frame, one field at a time."""
    if linktype == 1:
        p = 12
        if len(frame) < 14:
            return "malformed", -1, b""
        (et,) = struct.unpack(">H", frame[12:14])
        p = 14
        for _ in range(2):
            if et in (0x8100, 0x88A8) and p + 4 <= len(frame):
                (et,) = struct.unpack(">H", frame[p + 2 : p + 4])
                p += 4
        if et in (0x8100, 0x88A8):
            return "malformed", -1, b""
        if et != 0x0800:
            return "non_ipv4", -1, b""
    elif linktype in (101, 228):
        p = 0
    elif linktype == 113:
        if len(frame) < 16:
            return "malformed", -1, b""
        if struct.unpack(">H", frame[14:16])[0] != 0x0800:
            return "non_ipv4", -1, b""
        p = 16
    else:
        return "unsupported_linktype", -1, b""
    ip = frame[p:]
    if not ip:
        return "malformed", -1, b""
    if ip[0] >> 4 != 4:
        return "non_ipv4", -1, b""
    if len(ip) < 20:
        return "snapped", -1, b""
    ihl = (ip[0] & 15) * 4
    (total,) = struct.unpack(">H", ip[2:4])
    if ihl < 20 or total < ihl:
        return "malformed", -1, b""
    (frag,) = struct.unpack(">H", ip[6:8])
    if frag & 0x2000 or frag & 0x1FFF:
        return "ip_fragment", -1, b""
    if ip[9] != 17:
        return "non_udp", -1, b""
    udp = ip[ihl:]
    if len(udp) < 8:
        return "snapped", -1, b""
    dport, ulen = struct.unpack(">H", udp[2:4])[0], struct.unpack(">H", udp[4:6])[0]
    if ulen < 8 or ulen > total - ihl:
        return "malformed", -1, b""
    if ulen > len(udp):
        return "snapped", -1, b""
    return "ok", dport, udp[8:ulen]


def sms_datagram(payload_len: int = 40, counter: int = 0) -> bytes:
    """A minimal SMS transport datagram with a valid header CRC (header length 12)."""
    head = bytearray(
        struct.pack(">BBBHBI", 0x7E, 1, 14, payload_len, 5, 0x05) + struct.pack(">H", counter)
    )
    crc = 0xFFFF
    for byte in head:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return (
        bytes(head)
        + struct.pack(">H", crc)
        + bytes(range(payload_len % 256)) * (payload_len // 256)
        + bytes(payload_len % 256)
    )
