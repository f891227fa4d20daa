"""pcapng captures: sections (SHB) in either byte order, interfaces (IDB) with their own
link type and timestamp resolution, packets in EPB, SPB and obsolete PB blocks."""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

import numba
import numpy as np

from rdbev_data.errors import SourceError, UnsupportedFormatError

from ._base import read_head
from ._capture import CaptureReader, FrameWindow
from ._pcap import _u32
from ._udp import STATUS_BAD_INTERFACE
from ._window import CORRUPT, FULL, INCOMPLETE, SPECIAL, Window, stop_before_record

__all__ = ["PcapngReader", "walk_pcapng_blocks"]

SHB_TYPE = 0x0A0D0D0A
IDB_TYPE = 0x00000001
_BOM = 0x1A2B3C4D
_MAX_BLOCK_BYTES = 256 << 20
_OPT_TSRESOL, _OPT_TSOFFSET = 9, 14
_MAX_TSOFFSET_S = (2**63 - 1) // 1_000_000_000 // 2  # leaves room for the packet times


@numba.njit(cache=True, nogil=True)
def _u16(buf: np.ndarray, p: int, big: bool) -> int:
    if big:
        return int((np.int64(buf[p]) << 8) | np.int64(buf[p + 1]))
    return int((np.int64(buf[p + 1]) << 8) | np.int64(buf[p]))


@numba.njit(cache=True, nogil=True)
def _to_ns(ts: int, mul: int, div: int, shift: int) -> int:
    if shift < 0:
        return int((ts * mul) // div)
    if shift == 0:
        return int(ts * 1_000_000_000)
    frac = ts & ((np.int64(1) << shift) - 1)
    return int((ts >> shift) * 1_000_000_000 + ((frac * 1_000_000_000) >> shift))


@numba.njit(cache=True, nogil=True)
def walk_pcapng_blocks(
    buf: np.ndarray,
    pos: int,
    end: int,
    big: bool,
    if_link: np.ndarray,
    if_snap: np.ndarray,
    if_mul: np.ndarray,
    if_div: np.ndarray,
    if_shift: np.ndarray,
    if_offset_ns: np.ndarray,
    frame_off: np.ndarray,
    frame_len: np.ndarray,
    linktype: np.ndarray,
    time_ns: np.ndarray,
    status: np.ndarray,
    state: np.ndarray,
) -> tuple[int, int, int, int]:
    """Walk the blocks of one section of ``buf[pos:end]``, packets into the outputs.

    Interface ``k`` has link type ``if_link[k]``, snap length ``if_snap[k]`` and
    timestamp units converted by ``ts * if_mul[k] // if_div[k]`` (decimal resolution,
    ``if_shift[k] < 0``) or ``ts / 2**if_shift[k]`` seconds, plus ``if_offset_ns[k]``.
    ``state`` int64 (2,) carries (time of the last packet, simple packet blocks seen)
    across calls: an SPB has no timestamp and gets the time of the packet before it.
    Returns ``(n, next_pos, status, need)`` like :func:`walk_pcap_records`; SPECIAL
    stops at a section header or interface description block for the caller to parse.
    """
    cap = frame_off.shape[0]
    n_if = if_link.shape[0]
    n = 0
    while True:
        stop, need = stop_before_record(pos, end, n, cap, 8, 12)
        if stop >= 0:
            return n, pos, stop, need
        btype = _u32(buf, pos, big)
        if btype == 0x0A0D0D0A or btype == 1:
            return n, pos, 4, 0
        blen = _u32(buf, pos + 4, big)
        if blen < 12 or blen % 4 != 0 or blen > 268435456:
            return n, pos, 3, 0
        if pos + blen > end:
            return n, pos, 1, blen
        if btype == 6 or btype == 2 or btype == 3:
            if btype == 3:
                iface = 0
                orig = _u32(buf, pos + 8, big)
                caplen = min(orig, blen - 16)
                data = pos + 12
            else:
                iface = _u32(buf, pos + 8, big) if btype == 6 else _u16(buf, pos + 8, big)
                if blen < 32:  # 28 header bytes and the trailing length: read nothing past it
                    return n, pos, 3, 0
                caplen = _u32(buf, pos + 20, big)
                data = pos + 28
                if 28 + caplen > blen - 4:
                    return n, pos, 3, 0
            frame_off[n] = data
            if iface >= n_if:
                frame_len[n] = caplen
                linktype[n] = -1
                time_ns[n] = state[0]
                status[n] = STATUS_BAD_INTERFACE
            else:
                if btype == 3:
                    state[1] += 1
                    if if_snap[iface] > 0:
                        caplen = min(caplen, if_snap[iface])
                else:
                    ts = (_u32(buf, pos + 12, big) << 32) | _u32(buf, pos + 16, big)
                    state[0] = (
                        _to_ns(ts, if_mul[iface], if_div[iface], if_shift[iface])
                        + if_offset_ns[iface]
                    )
                frame_len[n] = caplen
                linktype[n] = if_link[iface]
                time_ns[n] = state[0]
                status[n] = 0
            n += 1
        pos += blen


class _Interfaces:
    def __init__(self) -> None:
        self.link: list[int] = []
        self.snap: list[int] = []
        self.mul: list[int] = []
        self.div: list[int] = []
        self.shift: list[int] = []
        self.offset_ns: list[int] = []

    def arrays(self) -> tuple[np.ndarray, ...]:
        return (
            np.array(self.link, np.int32),
            np.array(self.snap, np.int64),
            np.array(self.mul, np.int64),
            np.array(self.div, np.int64),
            np.array(self.shift, np.int64),
            np.array(self.offset_ns, np.int64),
        )

    def add(self, block: bytes, order: str) -> None:
        """Add the interface of an IDB; ValueError when it cannot be used (too short, an
        option past the block's end, a resolution or offset int64 nanoseconds cannot hold)."""
        if len(block) < 20:
            raise ValueError(f"{len(block)} bytes long, less than 20")
        link, _, snap = struct.unpack(order + "HHI", block[8:16])
        mul, div, shift, offset_s = 1000, 1, -1, 0  # default resolution: microseconds
        p = 16
        while p + 4 <= len(block) - 4:
            code, length = struct.unpack(order + "HH", block[p : p + 4])
            if code == 0:
                break
            if p + 4 + length > len(block) - 4:
                raise ValueError(f"option {code} of {length} bytes running past the block's end")
            value = block[p + 4 : p + 4 + length]
            if code == _OPT_TSRESOL and length >= 1:
                v = value[0]
                if v & 0x80:
                    if v & 0x7F > 62:
                        raise ValueError(f"timestamp resolution 2^-{v & 0x7F} s")
                    mul, div, shift = 1, 1, v & 0x7F
                elif v <= 9:
                    mul, div, shift = 10 ** (9 - v), 1, -1
                elif v <= 18:
                    mul, div, shift = 1, 10 ** (v - 9), -1
                else:
                    raise ValueError(f"timestamp resolution 10^-{v} s")
            elif code == _OPT_TSOFFSET and length >= 8:
                offset_s = struct.unpack(order + "q", value[:8])[0]
                if abs(offset_s) > _MAX_TSOFFSET_S:
                    raise ValueError(f"timestamp offset {offset_s} s")
            p += 4 + (length + 3) // 4 * 4
        self.link.append(link)
        self.snap.append(snap)
        self.mul.append(mul)
        self.div.append(div)
        self.shift.append(shift)
        self.offset_ns.append(offset_s * 1_000_000_000)


class PcapngReader(CaptureReader):
    """A pcapng file (``.pcapng``; classic pcap content is read by :class:`PcapReader`)."""

    format = "pcapng"
    extensions = (".pcapng", ".ntar")
    magics = (struct.pack("<I", SHB_TYPE),)

    def __init__(self, path: str | Path, *, strict: bool = False) -> None:
        super().__init__(path, strict=strict)
        head = read_head(self.path, 12)
        if not head.startswith(self.magics[0]):
            raise UnsupportedFormatError(
                f"{str(self.path)!r}: not a pcapng file (starts with {head[:4].hex()!r} at "
                "byte 0); expected a section header block"
            )
        if len(head) < 12:
            raise SourceError(
                f"{str(self.path)!r}: pcapng section header cut short at byte {len(head)}; "
                "the file holds no packets (re-copy it)"
            )

    def _frame_windows(self, max_records: int) -> Iterator[FrameWindow]:
        state = np.zeros(2, np.int64)
        with self.path.open("rb") as f:
            win = Window(f, 0)
            pos, big, order = 0, False, "<"
            ifs = _Interfaces()
            tables = ifs.arrays()
            while True:
                out = (
                    np.empty(max_records, np.int64),
                    np.empty(max_records, np.int64),
                    np.empty(max_records, np.int32),
                    np.empty(max_records, np.int64),
                    np.empty(max_records, np.uint8),
                )
                if_link, if_snap, if_mul, if_div, if_shift, if_offset = tables
                frame_off, frame_len, linktype, time_ns, status_out = out
                n, pos, status, need = walk_pcapng_blocks(
                    win.buf,
                    pos,
                    win.end,
                    big,
                    if_link,
                    if_snap,
                    if_mul,
                    if_div,
                    if_shift,
                    if_offset,
                    frame_off,
                    frame_len,
                    linktype,
                    time_ns,
                    status_out,
                    state,
                )
                if n:
                    yield FrameWindow(win.buf, *(a[:n] for a in out))
                if status == FULL:
                    continue
                if status == CORRUPT:
                    self._truncated(win.base + pos, "pcapng block with an impossible length")
                    break
                if status == SPECIAL:
                    head = win.buf[pos : pos + 12].tobytes()
                    if head[:4] == self.magics[0] and len(head) == 12:
                        bom = struct.unpack("<I", head[8:12])[0]
                        if bom not in (_BOM, 0x4D3C2B1A):
                            self._truncated(
                                win.base + pos, "pcapng section header without a byte-order magic"
                            )
                            break
                        big = bom != _BOM
                        order = ">" if big else "<"
                    blen = struct.unpack(order + "I", head[4:8])[0] if len(head) >= 8 else 0
                    if len(head) < 12 or pos + blen > win.end:
                        if win.eof:
                            self._truncated(win.base + pos, "pcapng block cut short")
                            break
                        pos = win.fill(pos, max(blen, 12))
                        continue
                    if blen < 12 or blen % 4:
                        self._truncated(win.base + pos, "pcapng block with an impossible length")
                        break
                    block = win.buf[pos : pos + blen].tobytes()
                    if head[:4] == self.magics[0]:
                        ifs = _Interfaces()
                    else:
                        try:
                            ifs.add(block, order)
                        except ValueError as exc:
                            self._truncated(
                                win.base + pos,
                                f"pcapng interface description block unusable ({exc})",
                            )
                            break
                    tables = ifs.arrays()
                    pos += blen
                    continue
                if win.eof:
                    if status == INCOMPLETE:
                        self._truncated(win.base + pos, "pcapng block cut short")
                    break
                pos = win.fill(pos, need)
        if state[1]:
            self._warn(
                f"{str(self.path)!r}: {int(state[1])} simple packet blocks carry no timestamp; "
                "each was given the time of the packet before it"
            )
