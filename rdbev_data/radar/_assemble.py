"""Reassembly of radar cube frames from SMS datagram batches.

Per batch the work is vectorised: :func:`._bulk.parse_datagrams` reads every header
field of every datagram at once, the batch is cut into runs of datagrams of one frame
(one Python step per run, not per datagram), and a finished frame's bytes are placed
by message counter and decoded straight from the batch buffers into the cube by one
numba kernel call per buffer (:func:`._kernels.decode_pieces`).  Frames whose pieces
do not hold whole 4-byte elements, and incomplete frames, go through a frame buffer
(:func:`._kernels.scatter_copy`, then :func:`._cube.decode_cube_bytes`) instead.

Placement: data datagrams carry consecutive cube bytes in message counter order, so
a datagram's bytes start where the ones of the counters before it end.  Reordered and
duplicated datagrams are therefore harmless.  After a lost datagram, later bytes are
placed only when every full data datagram of the frame has the same size (all known
streams); otherwise only the bytes before the gap are kept.  Without message counters
datagrams are placed in arrival order (and duplicates cannot be recognised).

Frame counters, per UDP port: a counter ahead of the newest opens a frame; one behind
it is late (counted, ignored) unless it is a start of frame not finished recently,
which means the sensor restarted its counter.  A frame's datagrams are kept (by
reference to their batch buffer) only until the frame is finished.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ..errors import DecodeError
from ..records import BinProperties, CubeFrame, DatagramBatch
from ._bulk import BadReason, ParsedDatagrams, parse_datagrams
from ._cube import (
    MISSING_VALUE,
    PROVENANCE_FALLBACK,
    decode_cube_bytes,
    missing_elements,
    strides_consistent,
    wire_layout,
)
from ._headers import (
    CUBE_HEADER_SIZE,
    DEBUG_HEADER_SIZE,
    PORT_HEADER_SIZE,
    AppProtocol,
    CubeHeader,
    DebugFlag,
    PortHeader,
    parse_bin_properties,
    parse_cube_header,
    parse_port_header,
)
from ._kernels import decode_pieces, fill_ranges, scatter_copy
from ._placement import RecentFrames, exclusive_cumsum, place_after_gap
from ._stats import AssemblyStats

__all__ = ["MAX_CUBE_BYTES", "CubeAssembler", "FrameTimes", "scan_headers"]

_U32 = 0xFFFFFFFF
MAX_CUBE_BYTES = 256 * 2**20  # larger cube headers are bad headers (reference cube: 1.6 MB)
_LOST_LIMIT = 1024  # forward jumps beyond this are counted as resets, not lost frames
_START_HEADERS = DEBUG_HEADER_SIZE + PORT_HEADER_SIZE + CUBE_HEADER_SIZE
_FOOTER_HEADERS = DEBUG_HEADER_SIZE + PORT_HEADER_SIZE
_KEEPABLE = ("missing_data", "missing_footer")


class FrameTimes(NamedTuple):
    """What :class:`CubeAssembler` ``(times_only=True)`` returns per frame instead of
    a :class:`~rdbev_data.records.CubeFrame`: the same fields less the cube and what
    is read from it (``time_ns``: receive time of the start-of-frame datagram;
    ``header_stamp_ns``: its message's header stamp, -1 when none)."""

    frame_counter: int
    sensor_time: int
    time_ns: int
    header_stamp_ns: int
    complete: bool
    udp_port: int


@dataclass
class _Chunk:
    """Datagrams of one frame from one run of one batch (arrays of equal length)."""

    data: np.ndarray  # the batch buffer, uint8
    payload_start: np.ndarray
    payload_length: np.ndarray
    counter: np.ndarray  # -1 where absent
    dflag: np.ndarray
    seq: np.ndarray  # arrival order over the assembler's life


@dataclass
class _Edge:
    """The start-of-frame or footer datagram of a frame."""

    counter: int
    seq: int
    chunk: int
    payload_start: int
    payload_length: int
    time_ns: int = 0
    stamp_ns: int = -1
    port_header: PortHeader | None = None
    cube_header: CubeHeader | None = None
    bin_properties: BinProperties | None = None
    problem: str | None = None


@dataclass
class _Frame:
    port: int
    frame_counter: int
    chunks: list[_Chunk] = field(default_factory=list)
    start: _Edge | None = None
    footer: _Edge | None = None
    extra_edges: int = 0  # repeated start/footer datagrams with the same counter
    jump: bool = False
    done: bool = False
    result: CubeFrame | FrameTimes | None = None


@dataclass
class _Plan:
    """Where the received data bytes of a frame go, and why it is incomplete (or None)."""

    reason: str | None
    chunk: np.ndarray | None = None
    src: np.ndarray | None = None
    length: np.ndarray | None = None
    dst: np.ndarray | None = None
    duplicates: int = 0


class CubeAssembler:
    """Turn SMS datagram batches into :class:`~rdbev_data.records.CubeFrame` s.

    ``feed`` returns the frames finished by that batch (per UDP port in frame order),
    ``flush`` those still open at the end.  A frame is complete when its start, every
    cube byte up to the volume and its footer arrived with one frame counter.
    Incomplete frames are dropped and counted by reason (:data:`._stats.FRAME_REASONS`);
    with ``keep_incomplete`` those missing only data or the footer are returned with
    the missing elements set to 32767 + 32767j, ``complete=False`` and
    ``missing_fraction``.  A frame stays open until a frame counter more than
    ``reorder_window_frames`` ahead starts on its port, so reordering across a frame
    boundary is tolerated.  A cube header announcing more than ``max_cube_bytes`` is a
    bad header (there is no payload CRC; this bounds what garbage can allocate).
    With ``decode_cubes=False`` only the counters are kept
    (``feed`` returns nothing): see :func:`scan_headers`.  With ``times_only`` every
    frame that would be returned is, as a :class:`FrameTimes`, with the same
    counters, and no cube is decoded (pass 1 of an ingest needs only the times).
    """

    def __init__(
        self,
        keep_incomplete: bool = False,
        *,
        reorder_window_frames: int = 1,
        decode_cubes: bool = True,
        max_cube_bytes: int = MAX_CUBE_BYTES,
        times_only: bool = False,
    ) -> None:
        if reorder_window_frames < 0:
            raise ValueError(f"reorder_window_frames {reorder_window_frames!r} must be >= 0")
        if max_cube_bytes <= 0:
            raise ValueError(f"max_cube_bytes {max_cube_bytes!r} must be > 0")
        self.max_cube_bytes = max_cube_bytes
        self.keep_incomplete = keep_incomplete
        self.reorder_window_frames = reorder_window_frames
        self.decode_cubes = decode_cubes
        self.times_only = times_only
        self.stats = AssemblyStats()
        self._open: dict[tuple[int, int], _Frame] = {}
        self._queues: dict[int, deque[_Frame]] = {}
        self._newest: dict[int, int] = {}
        self._recent: dict[int, RecentFrames] = {}  # frame counters finished lately, per port
        self._seq = 0
        self._scratch = np.empty(0, dtype=np.uint8)  # raw cube bytes, reused between frames

    # -- public -----------------------------------------------------------------

    def feed(self, batch: DatagramBatch) -> list[CubeFrame]:
        """Parse one batch; return the frames it finished."""
        return self._feed(batch, times=False)

    def flush(self) -> list[CubeFrame]:
        """Finish every open frame (end of stream) and return what is returnable."""
        return self._flush(times=False)

    def feed_times(self, batch: DatagramBatch) -> list[FrameTimes]:
        """:meth:`feed` of an assembler made with ``times_only``."""
        return self._feed(batch, times=True)

    def flush_times(self) -> list[FrameTimes]:
        """:meth:`flush` of an assembler made with ``times_only``."""
        return self._flush(times=True)

    def _check_mode(self, *, times: bool) -> None:
        if times != self.times_only:
            use = "feed_times/flush_times" if self.times_only else "feed/flush"
            raise ValueError(
                f"this assembler was made with times_only={self.times_only}: use {use}"
            )

    def _feed(self, batch: DatagramBatch, *, times: bool) -> list[Any]:
        self._check_mode(times=times)
        n = len(batch)
        if n <= 0:
            return []
        data = np.ascontiguousarray(batch.data, dtype=np.uint8).reshape(-1)
        parsed = parse_datagrams(data, batch.offsets)
        ports = np.asarray(batch.udp_port, dtype=np.int64)
        self._count(parsed, ports)
        rows = np.flatnonzero(
            (parsed.reason == BadReason.OK) & (parsed.app_protocol == AppProtocol.DEBUG)
        )
        if rows.size:
            pr = ports[rows]
            if bool((pr != pr[0]).any()):
                # one port after the other (arrival order kept within each), so that
                # interleaved radars still give long runs of one frame
                order = np.argsort(pr, kind="stable")
                rows, pr = rows[order], pr[order]
            fc = parsed.frame_counter[rows]
            cuts = np.flatnonzero((fc[1:] != fc[:-1]) | (pr[1:] != pr[:-1])) + 1
            bounds = np.concatenate(([0], cuts, [rows.size]))
            for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
                self._add_run(batch, data, parsed, rows[a:b], int(pr[a]), int(fc[a]))
        self._seq += n
        return self._drain()

    def _flush(self, *, times: bool) -> list[Any]:
        self._check_mode(times=times)
        for frame in list(self._open.values()):
            self._finish(frame)
        return self._drain()

    # -- counting ---------------------------------------------------------------

    def _count(self, p: ParsedDatagrams, ports: np.ndarray) -> None:
        for port in np.unique(ports).tolist():
            sel = ports == port
            stats = self.stats.port(int(port))
            reason = p.reason[sel]
            stats.datagrams += int(reason.size)
            stats.bytes += int(p.length[sel].sum())
            bad = np.bincount(reason, minlength=len(BadReason))
            for code in BadReason:
                if code and bad[code]:
                    stats.bad_by_reason[code.name.lower()] += int(bad[code])
            good = reason == BadReason.OK
            _add_counts(stats.app_protocols, p.app_protocol[sel][good])
            pid = p.port_id[sel][good]
            _add_counts(stats.port_ids, pid[pid >= 0])
            stats.segmented_datagrams += int(p.segmented[sel].sum())

    # -- frames -----------------------------------------------------------------

    def _add_run(
        self,
        batch: DatagramBatch,
        data: np.ndarray,
        p: ParsedDatagrams,
        rows: np.ndarray,
        port: int,
        frame_counter: int,
    ) -> None:
        frame = self._open.get((port, frame_counter))
        if frame is None:
            has_start = bool((p.debug_flags[rows] == DebugFlag.START).any())
            if not self._accept_new(port, frame_counter, has_start):
                self.stats.port(port).late_datagrams += int(rows.size)
                return
            frame = _Frame(port, frame_counter)
            self._open[(port, frame_counter)] = frame
            self._queues.setdefault(port, deque()).append(frame)
        chunk = _Chunk(
            data=data,
            payload_start=p.payload_start[rows],
            payload_length=p.payload_length[rows],
            counter=p.message_counter[rows],
            dflag=p.debug_flags[rows],
            seq=self._seq + rows,
        )
        frame.chunks.append(chunk)
        ci = len(frame.chunks) - 1
        for j in np.flatnonzero(
            (chunk.dflag == DebugFlag.START) | (chunk.dflag == DebugFlag.FOOTER)
        ).tolist():
            edge = _Edge(
                counter=int(chunk.counter[j]),
                seq=int(chunk.seq[j]),
                chunk=ci,
                payload_start=int(chunk.payload_start[j]),
                payload_length=int(chunk.payload_length[j]),
            )
            if chunk.dflag[j] == DebugFlag.START:
                row = int(rows[j])
                edge.time_ns = int(batch.time_ns[row])
                if batch.header_stamp_ns is not None:
                    edge.stamp_ns = int(batch.header_stamp_ns[row])
                frame.start = self._note_edge(frame, frame.start, edge, data, _read_start)
            else:
                frame.footer = self._note_edge(frame, frame.footer, edge, data, _read_footer)
        if frame.start is not None and frame.footer is not None:
            plan = self._plan(frame)
            if plan.reason is None:
                self._finish(frame, plan)

    @staticmethod
    def _note_edge(
        frame: _Frame,
        old: _Edge | None,
        new: _Edge,
        data: np.ndarray,
        read: Callable[[_Edge, np.ndarray], None],
    ) -> _Edge:
        if old is not None:
            if old.counter != new.counter:
                frame.jump = True
            else:
                frame.extra_edges += 1
            return old
        read(new, data)
        return new

    def _accept_new(self, port: int, fc: int, has_start: bool) -> bool:
        """Whether datagrams of frame ``fc`` (not open) open a frame, or are late.

        Ahead of the newest frame counter of the port: a new frame (older open frames
        beyond the reorder window are finished).  A counter finished recently, or
        behind without a start-of-frame datagram: late.  Behind with a start of frame:
        the sensor restarted its counter (open frames are finished).
        """
        newest = self._newest.get(port)
        stats = self.stats.port(port)
        if newest is None:
            self._newest[port] = fc
            return True
        ahead = (fc - newest) & _U32
        if ahead != 0 and ahead < 1 << 31:
            if ahead > _LOST_LIMIT:
                stats.frame_counter_resets += 1
            elif ahead > 1:
                stats.frames_lost += ahead - 1
            self._newest[port] = fc
            for frame in [f for f in self._open.values() if f.port == port]:
                if ((fc - frame.frame_counter) & _U32) > self.reorder_window_frames:
                    self._finish(frame)
            return True
        if not has_start or fc in self._recent.get(port, ()):
            return False
        stats.frame_counter_resets += 1
        for frame in [f for f in self._open.values() if f.port == port]:
            self._finish(frame)
        self._recent.pop(port, None)
        self._newest[port] = fc
        return True

    def _plan(self, f: _Frame) -> _Plan:
        start, footer = f.start, f.footer
        if start is None:
            return _Plan("missing_start")
        if start.problem is not None or (footer is not None and footer.problem is not None):
            return _Plan("bad_header")
        assert start.cube_header is not None
        if start.cube_header.volume_bytes > self.max_cube_bytes:
            return _Plan("bad_header")  # a corrupted header must not allocate terabytes
        if f.jump:
            return _Plan("counter_jump")
        chunks = f.chunks
        cnt = np.concatenate([c.counter for c in chunks])
        dfl = np.concatenate([c.dflag for c in chunks])
        cid = np.concatenate(
            [np.full(c.counter.size, i, dtype=np.int64) for i, c in enumerate(chunks)]
        )
        is_data = (dfl == DebugFlag.DATA) | (dfl == DebugFlag.END)
        idx = np.flatnonzero(is_data)
        duplicates = f.extra_edges
        use_counters = start.counter >= 0 and bool((cnt >= 0).all())
        if use_counters:
            key = (cnt[idx] - start.counter) & 0xFFFF
            last_key = -1
            if footer is not None:
                last_key = (footer.counter - start.counter) & 0xFFFF
                if last_key == 0 or last_key >= 0x8000:
                    return _Plan("counter_jump")
            if key.size and (
                key.min() == 0 or key.max() >= 0x8000 or (last_key >= 0 and key.max() >= last_key)
            ):
                return _Plan("counter_jump")
            order = np.argsort(key, kind="stable")
            ks = key[order]
            first = np.ones(ks.size, dtype=bool)
            first[1:] = ks[1:] != ks[:-1]
            duplicates += int(ks.size - first.sum())
            rows = idx[order[first]]
            keys = ks[first]
            expected = last_key - 1 if footer is not None else (int(keys[-1]) if keys.size else 0)
            gap = keys.size != expected
        else:
            seq = np.concatenate([c.seq for c in chunks])[idx]
            after = seq > start.seq
            rows = idx[after][np.argsort(seq[after], kind="stable")]
            keys = np.arange(1, rows.size + 1, dtype=np.int64)
            gap = False
        ps = np.concatenate([c.payload_start for c in chunks])
        pl = np.concatenate([c.payload_length for c in chunks])
        h = start.cube_header
        s_len = start.payload_length - _START_HEADERS - h.padding_bytes
        length = pl[rows] - DEBUG_HEADER_SIZE
        src = ps[rows] + DEBUG_HEADER_SIZE
        volume = h.volume_bytes
        if not gap:
            dst = exclusive_cumsum(length, s_len)
            covered = s_len + int(length.sum()) >= volume
        else:
            keep = place_after_gap(keys, length, dfl[rows])
            rows, keys, length, src = rows[keep[0]], keys[keep[0]], length[keep[0]], src[keep[0]]
            dst = keep[1] + s_len
            inside = np.minimum(dst + length, volume) - np.minimum(dst, volume)
            covered = min(s_len, volume) + int(inside.sum()) >= volume
        # the start datagram's own data is piece 0
        plan = _Plan(
            reason=None,
            chunk=np.concatenate(([start.chunk], cid[rows])),
            src=np.concatenate(([start.payload_start + _START_HEADERS + h.padding_bytes], src)),
            length=np.concatenate(([s_len], length)),
            dst=np.concatenate(([0], dst)),
            duplicates=duplicates,
        )
        if not covered:
            plan.reason = "missing_data"
        elif footer is None:
            plan.reason = "missing_footer"
        return plan

    def _finish(self, f: _Frame, plan: _Plan | None = None) -> None:
        f.done = True
        del self._open[(f.port, f.frame_counter)]
        self._recent.setdefault(f.port, RecentFrames()).add(f.frame_counter)
        if plan is None:
            plan = self._plan(f)
        stats = self.stats.port(f.port)
        stats.duplicate_datagrams += plan.duplicates
        if plan.reason is None:
            stats.frames_complete += 1
            self._result(f, plan, complete=True)
            f.chunks = []
            return
        stats.frames_incomplete += 1
        stats.incomplete_by_reason[plan.reason] += 1
        if self.keep_incomplete and plan.reason in _KEEPABLE:
            stats.frames_kept_incomplete += 1
            self._result(f, plan, complete=False)
        else:
            stats.frames_dropped[plan.reason] += 1
        f.chunks = []

    def _result(self, f: _Frame, plan: _Plan, *, complete: bool) -> None:
        """The frame returned for ``f`` (its cube decoded, or its times only)."""
        start = f.start
        if self.times_only:
            # returned frames have a readable start (see _plan and _KEEPABLE)
            assert start is not None and start.cube_header is not None
            assert start.port_header is not None
            f.result = FrameTimes(
                f.frame_counter,
                start.port_header.timestamp,
                start.time_ns,
                start.stamp_ns,
                complete,
                f.port,
            )
            fallback = not strides_consistent(start.cube_header)  # as decoding would say
        elif self.decode_cubes:
            f.result = self._build(f, plan, complete=complete)
            fallback = f.result.provenance == PROVENANCE_FALLBACK
        else:
            return
        if fallback:
            self.stats.port(f.port).frames_fallback_order += 1

    def _build(self, f: _Frame, plan: _Plan, *, complete: bool) -> CubeFrame:
        start = f.start
        assert start is not None and start.cube_header is not None and start.port_header is not None
        assert (
            plan.chunk is not None
            and plan.src is not None
            and plan.length is not None
            and plan.dst is not None
        )
        h = start.cube_header
        volume = h.volume_bytes
        big_endian = not start.port_header.little_endian
        aligned = bool(
            ((plan.dst & 3) == 0).all()
            and (((plan.length & 3) == 0) | (plan.dst + plan.length >= volume)).all()
        )
        if complete and aligned:
            # one pass from the datagrams into the cube (every element is covered)
            dims, out_strides, real, imag, provenance = wire_layout(h)
            cube = np.empty((h.n_chirp, h.n_rx, h.n_range, h.n_doppler, 2), dtype=np.int16)
            elements = cube.reshape(-1, 2)
            for ci in np.unique(plan.chunk).tolist():
                sel = plan.chunk == ci
                decode_pieces(
                    f.chunks[ci].data,
                    plan.src[sel],
                    plan.length[sel],
                    plan.dst[sel],
                    elements,
                    dims,
                    out_strides,
                    real,
                    imag,
                    big_endian,
                )
        else:
            if self._scratch.size < volume:
                self._scratch = np.empty(volume, dtype=np.uint8)
            raw = self._scratch[:volume]
            if not complete:
                raw[:] = 0
            for ci in np.unique(plan.chunk).tolist():
                sel = plan.chunk == ci
                scatter_copy(f.chunks[ci].data, plan.src[sel], plan.length[sel], raw, plan.dst[sel])
            cube, provenance = decode_cube_bytes(raw, h, little_endian=not big_endian)
        missing_fraction = 0.0
        if not complete:
            missing = np.ones(volume, dtype=np.uint8)
            fill_ranges(missing, plan.dst, plan.length, np.uint8(0))
            gone = missing_elements(missing, h)
            cube[gone] = MISSING_VALUE
            missing_fraction = float(gone.mean())
        footer = f.footer
        return CubeFrame(
            cube=cube,
            frame_counter=f.frame_counter,
            sensor_time=start.port_header.timestamp,
            time_ns=start.time_ns,
            complete=complete,
            missing_fraction=missing_fraction,
            bin_properties=footer.bin_properties if footer is not None else None,
            header_stamp_ns=start.stamp_ns,
            first_range_gate=h.first_range_gate,
            element_type=h.element_type,
            provenance=provenance,
            udp_port=f.port,
        )

    def _drain(self) -> list[Any]:
        out: list[Any] = []
        for queue in self._queues.values():
            while queue and queue[0].done:
                frame = queue.popleft()
                if frame.result is not None:
                    out.append(frame.result)
                    frame.result = None
        if len(self._queues) > 1:
            out.sort(key=lambda fr: fr.time_ns)
        return out


def _add_counts(target: dict[int, int], values: np.ndarray) -> None:
    if values.size == 0:
        return
    keys, counts = np.unique(values, return_counts=True)
    for k, c in zip(keys.tolist(), counts.tolist(), strict=True):
        target[int(k)] = target.get(int(k), 0) + int(c)


def _payload(edge: _Edge, data: np.ndarray, size: int) -> bytes:
    return data[edge.payload_start : edge.payload_start + min(edge.payload_length, size)].tobytes()


def _read_start(edge: _Edge, data: np.ndarray) -> None:
    payload = _payload(edge, data, _START_HEADERS)
    try:
        edge.port_header = parse_port_header(payload, DEBUG_HEADER_SIZE)
        edge.cube_header = parse_cube_header(
            payload, _FOOTER_HEADERS, little_endian=edge.port_header.little_endian
        )
    except DecodeError as exc:
        edge.problem = f"start of frame: {exc}"
        return
    edge.problem = edge.cube_header.problem()
    if (
        edge.problem is None
        and edge.payload_length < _START_HEADERS + edge.cube_header.padding_bytes
    ):
        edge.problem = (
            f"start of frame: payload of {edge.payload_length} bytes ends inside the "
            f"{edge.cube_header.padding_bytes} padding bytes after the cube header"
        )


def _read_footer(edge: _Edge, data: np.ndarray) -> None:
    payload = _payload(edge, data, _FOOTER_HEADERS + 12)
    try:
        port = parse_port_header(payload, DEBUG_HEADER_SIZE)
        edge.port_header = port
        edge.bin_properties = parse_bin_properties(
            payload, _FOOTER_HEADERS, little_endian=port.little_endian
        )
    except DecodeError as exc:
        edge.problem = f"footer: {exc}"


def scan_headers(batches: Iterable[DatagramBatch]) -> AssemblyStats:
    """Count what :class:`CubeAssembler` would report (datagrams, bad datagrams by
    reason, app protocols, port ids, frames complete/incomplete) without copying or
    decoding any cube: for ``rdbev inspect``."""
    assembler = CubeAssembler(decode_cubes=False)
    for batch in batches:
        assembler.feed(batch)
    assembler.flush()
    return assembler.stats
