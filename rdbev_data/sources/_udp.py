"""Ethernet / IPv4 / UDP framing of captured frames, in bulk.

Captures are parsed by hand rather than with dpkt or scapy: those build one Python
object per packet (a few microseconds each), while the radar sends about 21,000
datagrams per second and ingest must run at 200,000+ datagrams/s.  The readers walk the
record headers of a whole buffer into offset arrays (numba), this module turns frame
offsets into UDP payload offsets in one call, and :func:`gather` packs the payloads
contiguously for a :class:`~rdbev_data.records.DatagramBatch`.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "LINKTYPE_ETHERNET",
    "LINKTYPE_IPV4",
    "LINKTYPE_LINUX_SLL",
    "LINKTYPE_RAW",
    "SKIP_REASONS",
    "STATUS_OK",
    "gather",
    "udp_payloads",
]

LINKTYPE_ETHERNET = 1
LINKTYPE_RAW = 101  # raw IP, no link header
LINKTYPE_LINUX_SLL = 113  # Linux "cooked" capture (tcpdump -i any)
LINKTYPE_IPV4 = 228

STATUS_OK = 0
# Status code -> skip reason (index = code).  Every frame that is not delivered is
# counted under one of these.
SKIP_REASONS = (
    "ok",
    "non_ipv4",  # ARP, IPv6, LLDP, ...
    "non_udp",  # TCP, ICMP, ...
    "ip_fragment",  # fragmented IPv4 (not reassembled)
    "snapped",  # UDP datagram longer than the captured bytes (snaplen)
    "malformed",  # inconsistent header lengths
    "unsupported_linktype",
    "bad_interface",  # pcapng packet naming an interface that was never described
)
_NON_IPV4, _NON_UDP, _FRAGMENT, _SNAPPED, _MALFORMED, _LINKTYPE = 1, 2, 3, 4, 5, 6
STATUS_BAD_INTERFACE = 7


@numba.njit(cache=True, nogil=True)
def _be16(buf: np.ndarray, p: int) -> int:
    return int((np.int64(buf[p]) << 8) | np.int64(buf[p + 1]))


@numba.njit(cache=True, nogil=True)
def udp_payloads(
    buf: np.ndarray,
    frame_off: np.ndarray,
    frame_len: np.ndarray,
    linktype: np.ndarray,
    status_in: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """UDP payload of each captured frame.

    ``buf`` uint8; frame i is ``buf[frame_off[i] : frame_off[i] + frame_len[i]]`` with link
    type ``linktype[i]``; ``status_in[i]`` non-zero marks a frame already rejected.
    Returns ``(payload_off, payload_len, dst_port, status)`` (int64, int64, int32, uint8);
    ``status`` indexes :data:`SKIP_REASONS` (0 = a UDP datagram).
    """
    n = frame_off.shape[0]
    pay_off = np.zeros(n, np.int64)
    pay_len = np.zeros(n, np.int64)
    port = np.full(n, -1, np.int32)
    status = np.zeros(n, np.uint8)
    for i in range(n):
        if status_in[i] != 0:
            status[i] = status_in[i]
            continue
        start = frame_off[i]
        end = start + frame_len[i]
        lt = linktype[i]
        if lt == 1:
            p = start + 12
            if p + 2 > end:
                status[i] = _MALFORMED
                continue
            ethertype = _be16(buf, p)
            p += 2
            for _ in range(2):  # 802.1Q / 802.1ad tags, at most two (QinQ)
                if ethertype != 0x8100 and ethertype != 0x88A8:
                    break
                if p + 4 > end:
                    break
                ethertype = _be16(buf, p + 2)
                p += 4
            if ethertype == 0x8100 or ethertype == 0x88A8:
                status[i] = _MALFORMED
                continue
            if ethertype != 0x0800:
                status[i] = _NON_IPV4
                continue
            ip = p
        elif lt == 101 or lt == 228 or lt == 12 or lt == 14:
            ip = start
        elif lt == 113:
            if start + 16 > end:
                status[i] = _MALFORMED
                continue
            if _be16(buf, start + 14) != 0x0800:
                status[i] = _NON_IPV4
                continue
            ip = start + 16
        else:
            status[i] = _LINKTYPE
            continue
        if ip >= end:
            status[i] = _MALFORMED
            continue
        if (buf[ip] >> 4) != 4:
            status[i] = _NON_IPV4
            continue
        if ip + 20 > end:
            status[i] = _SNAPPED
            continue
        ihl = np.int64(buf[ip] & 15) * 4
        total = _be16(buf, ip + 2)
        if ihl < 20 or total < ihl:
            status[i] = _MALFORMED
            continue
        frag = _be16(buf, ip + 6)
        if (frag & 0x2000) != 0 or (frag & 0x1FFF) != 0:
            status[i] = _FRAGMENT
            continue
        if buf[ip + 9] != 17:
            status[i] = _NON_UDP
            continue
        udp = ip + ihl
        if udp + 8 > end:
            status[i] = _SNAPPED
            continue
        ulen = _be16(buf, udp + 4)
        if ulen < 8 or ulen > total - ihl:
            status[i] = _MALFORMED
            continue
        if udp + ulen > end:
            status[i] = _SNAPPED
            continue
        port[i] = np.int32(_be16(buf, udp + 2))
        pay_off[i] = udp + 8
        pay_len[i] = ulen - 8
    return pay_off, pay_len, port, status


@numba.njit(cache=True, nogil=True)
def gather(buf: np.ndarray, off: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Copy slices ``buf[off[i] : off[i] + length[i]]`` back to back.

    Returns ``(data uint8, offsets int64 (n + 1,))`` as :class:`DatagramBatch` wants them.
    """
    n = off.shape[0]
    offsets = np.zeros(n + 1, np.int64)
    for i in range(n):
        offsets[i + 1] = offsets[i] + length[i]
    data = np.empty(offsets[n], np.uint8)
    for i in range(n):
        data[offsets[i] : offsets[i + 1]] = buf[off[i] : off[i] + length[i]]
    return data, offsets
