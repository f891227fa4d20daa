"""Classic pcap (libpcap) captures: both byte orders, microsecond and nanosecond times."""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

import numba
import numpy as np

from rdbev_data.errors import SourceError, UnsupportedFormatError

from ._base import read_head
from ._capture import CaptureReader, FrameWindow
from ._window import CORRUPT, END, FULL, INCOMPLETE, Window, stop_before_record

__all__ = ["PcapReader", "walk_pcap_records"]

GLOBAL_HEADER_BYTES = 24
RECORD_HEADER_BYTES = 16
# magic as read little-endian -> (big-endian file, nanosecond timestamps)
_MAGICS = {
    0xA1B2C3D4: (False, False),
    0xD4C3B2A1: (True, False),
    0xA1B23C4D: (False, True),
    0x4D3CB2A1: (True, True),
}
_MAX_RECORD_BYTES = 64 << 20


@numba.njit(cache=True, nogil=True)
def _u32(buf: np.ndarray, p: int, big: bool) -> int:
    if big:
        return int(
            (np.int64(buf[p]) << 24)
            | (np.int64(buf[p + 1]) << 16)
            | (np.int64(buf[p + 2]) << 8)
            | np.int64(buf[p + 3])
        )
    return int(
        (np.int64(buf[p + 3]) << 24)
        | (np.int64(buf[p + 2]) << 16)
        | (np.int64(buf[p + 1]) << 8)
        | np.int64(buf[p])
    )


@numba.njit(cache=True, nogil=True)
def walk_pcap_records(
    buf: np.ndarray,
    pos: int,
    end: int,
    big: bool,
    nanos: bool,
    max_caplen: int,
    frame_off: np.ndarray,
    frame_len: np.ndarray,
    time_ns: np.ndarray,
) -> tuple[int, int, int, int]:
    """Walk complete pcap records of ``buf[pos:end]`` into the output arrays.

    Returns ``(n, next_pos, status, need)``: ``n`` records written; reading stopped at
    ``next_pos`` because of ``status`` (END, INCOMPLETE needing ``need`` bytes from
    ``next_pos``, FULL output arrays, CORRUPT record header).
    """
    cap = frame_off.shape[0]
    n = 0
    frac_ns = 1 if nanos else 1000
    while True:
        stop, need = stop_before_record(pos, end, n, cap, 16, 16)
        if stop >= 0:
            return n, pos, stop, need
        caplen = _u32(buf, pos + 8, big)
        if caplen > max_caplen:
            return n, pos, 3, 0
        if pos + 16 + caplen > end:
            return n, pos, 1, 16 + caplen
        time_ns[n] = _u32(buf, pos, big) * 1_000_000_000 + _u32(buf, pos + 4, big) * frac_ns
        frame_off[n] = pos + 16
        frame_len[n] = caplen
        n += 1
        pos += 16 + caplen


class PcapReader(CaptureReader):
    """A classic pcap file (``.pcap``, also ``.pcapng`` files that are classic inside)."""

    format = "pcap"
    extensions = (".pcap", ".cap", ".dmp")
    magics = tuple(struct.pack("<I", m) for m in _MAGICS)

    def __init__(self, path: str | Path, *, strict: bool = False) -> None:
        super().__init__(path, strict=strict)
        head = read_head(self.path, GLOBAL_HEADER_BYTES)
        magic = struct.unpack("<I", head[:4])[0] if len(head) >= 4 else -1
        if magic not in _MAGICS:
            raise UnsupportedFormatError(
                f"{str(self.path)!r}: not a pcap file (starts with {head[:4].hex()!r} at "
                "byte 0); expected a libpcap magic number"
            )
        if len(head) < GLOBAL_HEADER_BYTES:
            raise SourceError(
                f"{str(self.path)!r}: pcap global header cut short at byte {len(head)} of "
                f"{GLOBAL_HEADER_BYTES}; the file holds no packets (re-copy it)"
            )
        self._big, self._nanos = _MAGICS[magic]
        order = ">" if self._big else "<"
        snaplen, network = struct.unpack(order + "II", head[16:24])
        self.snaplen = int(snaplen)
        self.linktype = int(network & 0xFFFF)  # upper bits carry FCS information
        self._max_caplen = min(max(self.snaplen, 262144), _MAX_RECORD_BYTES)

    def _frame_windows(self, max_records: int) -> Iterator[FrameWindow]:
        with self.path.open("rb") as f:
            win = Window(f, GLOBAL_HEADER_BYTES)
            pos = 0
            while True:
                frame_off = np.empty(max_records, np.int64)
                frame_len = np.empty(max_records, np.int64)
                time_ns = np.empty(max_records, np.int64)
                n, pos, status, need = walk_pcap_records(
                    win.buf,
                    pos,
                    win.end,
                    self._big,
                    self._nanos,
                    self._max_caplen,
                    frame_off,
                    frame_len,
                    time_ns,
                )
                if n:
                    yield FrameWindow(
                        win.buf,
                        frame_off[:n],
                        frame_len[:n],
                        np.full(n, self.linktype, np.int32),
                        time_ns[:n],
                        np.zeros(n, np.uint8),
                    )
                if status == FULL:
                    continue
                if status == CORRUPT:
                    self._truncated(win.base + pos, "pcap record header with an impossible length")
                    return
                if status in (END, INCOMPLETE) and win.eof:
                    if status == INCOMPLETE:
                        self._truncated(win.base + pos, "pcap record cut short")
                    return
                pos = win.fill(pos, need)
