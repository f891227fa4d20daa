"""What pcap and pcapng readers share: UDP streams named ``"udp:<dst port>"``.

A capture reader only walks its container into :class:`FrameWindow` s (captured frames
with times and link types); this base turns them into UDP payloads, per-port stream
statistics, messages and datagram batches.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from dataclasses import dataclass

import numpy as np

from rdbev_data.errors import SourceError
from rdbev_data.records import DatagramBatch, RawMessage, StreamInfo

from ._base import ReaderBase
from ._kinds import kind_of_udp
from ._udp import SKIP_REASONS, gather, udp_payloads

__all__ = ["CaptureReader", "FrameWindow"]

_SCAN_RECORDS = 1 << 16
_SMS_SAMPLES = 3  # first datagrams of a port checked for the SMS header


@dataclass
class FrameWindow:
    """Frames ``buf[frame_off[i] : frame_off[i] + frame_len[i]]`` (captured bytes)."""

    buf: np.ndarray  # uint8
    frame_off: np.ndarray  # int64 (n,)
    frame_len: np.ndarray  # int64 (n,)
    linktype: np.ndarray  # int32 (n,)
    time_ns: np.ndarray  # int64 (n,)
    status: np.ndarray  # uint8 (n,): non-zero = rejected by the container walker


@dataclass
class _UdpWindow:
    buf: np.ndarray
    time_ns: np.ndarray
    off: np.ndarray
    length: np.ndarray
    port: np.ndarray
    status: np.ndarray


def _port_of(name: str) -> int:
    prefix, _, port = name.partition(":")
    if prefix != "udp" or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise SourceError(f"capture stream names look like 'udp:55555', got {name!r}")
    return int(port)


class CaptureReader(ReaderBase):
    """Base of the capture readers; subclasses implement :meth:`_frame_windows`."""

    def _frame_windows(self, max_records: int) -> Iterator[FrameWindow]:
        raise NotImplementedError

    def _udp_windows(self, max_records: int) -> Iterator[_UdpWindow]:
        for w in self._frame_windows(max_records):
            off, length, port, status = udp_payloads(
                w.buf, w.frame_off, w.frame_len, w.linktype, w.status
            )
            yield _UdpWindow(w.buf, w.time_ns, off, length, port, status)

    def _scan(self) -> list[StreamInfo]:
        counts = np.zeros(65536, np.int64)
        start = np.full(65536, np.iinfo(np.int64).max, np.int64)
        end = np.full(65536, np.iinfo(np.int64).min, np.int64)
        reasons = np.zeros(len(SKIP_REASONS), np.int64)
        samples: dict[int, list[bytes]] = {}
        for w in self._udp_windows(_SCAN_RECORDS):
            reasons += np.bincount(w.status, minlength=len(SKIP_REASONS))[: len(SKIP_REASONS)]
            ok = np.flatnonzero(w.status == 0)
            ports = w.port[ok]
            times = w.time_ns[ok]
            counts += np.bincount(ports, minlength=65536)
            np.minimum.at(start, ports, times)
            np.maximum.at(end, ports, times)
            for p in np.unique(ports):
                have = samples.setdefault(int(p), [])
                if len(have) < _SMS_SAMPLES:
                    for i in ok[ports == p][: _SMS_SAMPLES - len(have)]:
                        have.append(w.buf[w.off[i] : w.off[i] + w.length[i]].tobytes())
        for code in range(1, len(SKIP_REASONS)):
            self._count_skip(SKIP_REASONS[code], int(reasons[code]))
        return [
            StreamInfo(
                name=f"udp:{p}",
                msgtype="udp",
                kind=kind_of_udp(samples[int(p)]),
                source=str(self.path),
                count=int(counts[p]),
                start_ns=int(start[p]),
                end_ns=int(end[p]),
                serialization="raw",
            )
            for p in np.flatnonzero(counts)
        ]

    def _port_mask(self, streams: Collection[str] | None) -> np.ndarray:
        mask = np.zeros(65536, bool)
        for name in self._stream_map(streams):
            mask[_port_of(name)] = True
        return mask

    def messages(self, streams: Collection[str] | None = None) -> Iterator[RawMessage]:
        mask = self._port_mask(streams)
        for w in self._udp_windows(_SCAN_RECORDS):
            ok = np.flatnonzero(w.status == 0)
            for i in ok[mask[w.port[ok]]]:
                a = int(w.off[i])
                yield RawMessage(
                    f"udp:{int(w.port[i])}",
                    int(w.time_ns[i]),
                    w.buf[a : a + int(w.length[i])].tobytes(),
                )

    def _batches(
        self, streams: Collection[str], max_datagrams: int, payload_field: str
    ) -> Iterator[DatagramBatch]:
        """Batches per port, at most ``max_datagrams`` each, ordered by first datagram
        time; ``payload_field`` does not apply to captures."""
        mask = self._port_mask(streams)
        for w in self._udp_windows(max_datagrams):
            ok = np.flatnonzero(w.status == 0)
            sel = ok[mask[w.port[ok]]]
            if sel.shape[0] == 0:
                continue
            ports = w.port[sel]
            _, first = np.unique(ports, return_index=True)
            batches = []
            for k in np.sort(first):
                p = ports[k]
                j = sel[ports == p]
                data, offsets = gather(w.buf, w.off[j], w.length[j])
                batches.append(
                    DatagramBatch(
                        data=data,
                        offsets=offsets,
                        time_ns=w.time_ns[j].copy(),
                        udp_port=np.full(j.shape[0], p, np.int32),
                        stream=f"udp:{int(p)}",
                        header_stamp_ns=None,
                    )
                )
            batches.sort(key=lambda b: int(b.time_ns[0]))
            yield from batches
