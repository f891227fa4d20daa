"""Plain MCAP files (``.mcap``): ros2msg/ros1msg/ros2idl schemas, cdr or ros1 messages.

With an intact summary (footer -> chunk indexes, schemas, channels) the reader seeks
chunk by chunk and takes per-channel statistics from the message indexes.  Without one
(the file was cut short, or written without a summary) it scans the data section once,
keeps every complete record before the cut (uncompressed chunks even partially) and
reports in ``truncated_at`` where the first record it could not take begins (in an
uncompressed chunk cut short, the record inside it, not the chunk).  Messages come out in log-time order: chunks whose
time ranges overlap are merged before sorting.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from io import BufferedIOBase
from pathlib import Path

import numpy as np

from rdbev_data.errors import DecodeError, SourceError, UnsupportedFormatError
from rdbev_data.records import StreamInfo

from ._base import read_head
from ._kinds import kind_of_msgtype
from ._mcap_records import (
    FOOTER_BYTES,
    MAGIC,
    OP,
    ChannelRecord,
    SchemaRecord,
    decompress,
    message_fields,
    parse_channel,
    parse_chunk_header,
    parse_chunk_index,
    parse_schema,
    walk_mcap_records,
)
from ._messages import MessageReaderBase, MessageWindow
from ._typestore import register_definition
from ._window import CORRUPT, END, FULL, INCOMPLETE, Window

__all__ = ["McapLogReader"]

_WALK_RECORDS = 1 << 16
_SERIALIZATION = {"cdr": "cdr", "ros1": "ros1"}


@dataclass(frozen=True)
class _Part:
    """Bytes ``[offset, offset + length)`` of the file holding messages: a whole chunk
    record (``chunk``), a chunk record cut by the end of the file (``partial``), or a run
    of top-level message records (``region``)."""

    kind: str
    offset: int
    length: int
    start_ns: int
    end_ns: int


def _walk_all(buf: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """Every complete record of ``buf``: (ops, bodies, lengths, stop position, status)."""
    ops, bodies, lengths = [], [], []
    pos = 0
    while True:
        op = np.empty(_WALK_RECORDS, np.uint8)
        body = np.empty(_WALK_RECORDS, np.int64)
        length = np.empty(_WALK_RECORDS, np.int64)
        n, pos, status, _ = walk_mcap_records(buf, pos, buf.shape[0], op, body, length)
        ops.append(op[:n])
        bodies.append(body[:n])
        lengths.append(length[:n])
        if status != FULL:
            return np.concatenate(ops), np.concatenate(bodies), np.concatenate(lengths), pos, status


def _normalize_type(name: str) -> str:
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


class McapLogReader(MessageReaderBase):
    """A single MCAP file (also a rosbag2 ``.mcap`` storage file opened on its own)."""

    format = "mcap"
    extensions = (".mcap",)
    magics = (MAGIC,)

    def __init__(self, path: str | Path, *, strict: bool = False) -> None:
        super().__init__(path, strict=strict)
        head = read_head(self.path, len(MAGIC) + 9)
        if not head.startswith(MAGIC[: len(head)]) or len(head) < len(MAGIC):
            if head.startswith(MAGIC[: len(head)]):
                raise SourceError(
                    f"{str(self.path)!r}: MCAP magic cut short at byte {len(head)}; the file "
                    "holds no messages (re-copy it)"
                )
            raise UnsupportedFormatError(
                f"{str(self.path)!r}: not an MCAP file (starts with {head[:8].hex()!r} at "
                "byte 0); expected the MCAP magic"
            )
        self._schemas: dict[int, SchemaRecord] = {}
        self._channels: dict[int, ChannelRecord] = {}
        self._stats: dict[int, list[int]] = {}
        self._parts: list[_Part] = []
        self._stream_of_channel: dict[int, str] = {}
        self._corrupt: set[int] = set()

    # -- index -------------------------------------------------------------------------

    def _scan(self) -> list[StreamInfo]:
        with self.path.open("rb") as f:
            if not self._read_summary(f):
                self._schemas, self._channels, self._stats, self._parts = {}, {}, {}, []
                self._scan_data(f)
        return self._make_streams()

    def _add_schema(self, rec: SchemaRecord) -> None:
        self._schemas[rec.id] = rec

    def _add_channel(self, rec: ChannelRecord) -> None:
        self._channels[rec.id] = rec

    def _add_times(self, chan: np.ndarray, times: np.ndarray) -> None:
        if chan.shape[0] == 0:
            return
        order = np.argsort(chan, kind="stable")
        chan, times = chan[order], times[order]
        ids, first, counts = np.unique(chan, return_index=True, return_counts=True)
        for cid, a, k in zip(ids.tolist(), first.tolist(), counts.tolist(), strict=True):
            t = times[a : a + k]
            lo, hi = int(t.min()), int(t.max())
            have = self._stats.get(cid)
            if have is None:
                self._stats[cid] = [k, lo, hi]
            else:
                have[0] += k
                have[1] = min(have[1], lo)
                have[2] = max(have[2], hi)

    def _read_summary(self, f: BufferedIOBase) -> bool:
        tail = b""
        if self.size_bytes >= len(MAGIC) + FOOTER_BYTES:
            f.seek(self.size_bytes - FOOTER_BYTES)
            tail = f.read(FOOTER_BYTES)
        if tail[-len(MAGIC) :] != MAGIC or tail[0] != OP.FOOTER:
            self._warn(
                f"{str(self.path)!r}: no MCAP footer at the end of the file (cut short?); "
                "the data section was scanned instead of the index"
            )
            return False
        (summary_start,) = struct.unpack_from("<Q", tail, 9)
        if not len(MAGIC) < summary_start <= self.size_bytes - FOOTER_BYTES:
            return False
        f.seek(summary_start)
        summary = np.frombuffer(f.read(self.size_bytes - FOOTER_BYTES - summary_start), np.uint8)
        ops, bodies, lengths, _, status = _walk_all(summary)
        if status != END:
            return False
        indexes = []
        message_count = -1
        for op, b, n in zip(ops.tolist(), bodies.tolist(), lengths.tolist(), strict=True):
            body = summary[b : b + n].tobytes()
            try:
                if op == OP.SCHEMA:
                    self._add_schema(parse_schema(body))
                elif op == OP.CHANNEL:
                    self._add_channel(parse_channel(body))
                elif op == OP.CHUNK_INDEX:
                    indexes.append(parse_chunk_index(body))
                elif op == OP.STATISTICS:
                    (message_count,) = struct.unpack_from("<Q", body)
            except (struct.error, ValueError, UnicodeDecodeError):
                return False
        if not indexes:
            return message_count == 0  # an intact file without messages
        if not self._channels:
            return False
        for ci in indexes:
            if ci.chunk_offset + ci.chunk_length + ci.message_index_length > self.size_bytes:
                return False
            self._parts.append(
                _Part("chunk", ci.chunk_offset, ci.chunk_length, ci.start_ns, ci.end_ns)
            )
            if ci.message_index_length:
                f.seek(ci.chunk_offset + ci.chunk_length)
                block = np.frombuffer(f.read(ci.message_index_length), np.uint8)
                try:
                    self._index_times(block)
                except ValueError:
                    return False  # a damaged index: the data section is scanned instead
            else:
                loaded = self._load(f, self._parts[-1])
                if loaded is not None:
                    self._add_times(loaded[1], loaded[2])
        return True

    def _index_times(self, block: np.ndarray) -> None:
        ops, bodies, lengths, _, _ = _walk_all(block)
        for b, n in zip(
            bodies[ops == OP.MESSAGE_INDEX].tolist(),
            lengths[ops == OP.MESSAGE_INDEX].tolist(),
            strict=True,
        ):
            body = block[b : b + n]
            if n < 6:
                raise ValueError(f"message index record of {n} bytes")
            cid = int(body[0]) | (int(body[1]) << 8)
            (nbytes,) = struct.unpack("<I", body[2:6].tobytes())
            if 6 + nbytes > n or nbytes % 16:
                raise ValueError(f"message index entries of {nbytes} bytes in a {n}-byte record")
            pairs = body[6 : 6 + nbytes].view("<u8").astype(np.int64)
            times = pairs[0::2]
            self._add_times(np.full(times.shape[0], cid, np.int32), times)

    def _scan_data(self, f: BufferedIOBase) -> None:
        win = Window(f, len(MAGIC))
        pos = 0
        while True:
            op = np.empty(_WALK_RECORDS, np.uint8)
            body = np.empty(_WALK_RECORDS, np.int64)
            length = np.empty(_WALK_RECORDS, np.int64)
            n, stop, status, need = walk_mcap_records(win.buf, pos, win.end, op, body, length)
            if self._scan_records(win, op[:n], body[:n], length[:n]):
                return
            pos = stop
            if status == FULL:
                continue
            if status == CORRUPT:
                self._truncated(win.base + pos, "MCAP record with an impossible length")
                return
            if win.eof:
                if status == INCOMPLETE:
                    self._truncated(self._partial_chunk(win, pos), "MCAP record cut short")
                else:
                    self._truncated(win.base + pos, "file ends without the MCAP data-end record")
                return
            pos = win.fill(pos, need)

    def _scan_records(
        self, win: Window, op: np.ndarray, body: np.ndarray, length: np.ndarray
    ) -> bool:
        """Take schemas, channels, chunks and top-level messages of one window; True at
        the end of the data section."""
        msgs = np.flatnonzero(op == OP.MESSAGE)
        if msgs.shape[0]:
            chan, times, _, _ = message_fields(win.buf, body[msgs], length[msgs])
            self._add_times(chan[chan >= 0], times[chan >= 0])
            first, last = msgs[0], msgs[-1]
            self._parts.append(
                _Part(
                    "region",
                    win.base + int(body[first]) - 9,
                    int(body[last] + length[last] - body[first] + 9),
                    int(times.min()),
                    int(times.max()),
                )
            )
        for i in np.flatnonzero(op != OP.MESSAGE).tolist():
            code, b, n = int(op[i]), int(body[i]), int(length[i])
            if code in (OP.DATA_END, OP.FOOTER):
                return True
            if code == OP.CHUNK:
                part = _Part("chunk", win.base + b - 9, n + 9, 0, 0)
                loaded = self._load_bytes(win.buf[b - 9 : b + n].tobytes(), part, scan=True)
                if loaded is not None:
                    self._add_times(loaded[1], loaded[2])
                    times = loaded[2]
                    if times.shape[0]:
                        self._parts.append(
                            _Part(
                                "chunk",
                                part.offset,
                                part.length,
                                int(times.min()),
                                int(times.max()),
                            )
                        )
            elif code in (OP.SCHEMA, OP.CHANNEL):
                self._scan_meta(code, win.buf[b : b + n].tobytes(), win.base + b - 9)
        return False

    def _scan_meta(self, code: int, body: bytes, offset: int) -> None:
        try:
            if code == OP.SCHEMA:
                self._add_schema(parse_schema(body))
            else:
                self._add_channel(parse_channel(body))
        except (struct.error, ValueError, UnicodeDecodeError):
            self._count_skip("corrupt_record")
            self._warn(f"{str(self.path)!r}: corrupt MCAP record at byte {offset} skipped")

    def _partial_chunk(self, win: Window, pos: int) -> int:
        """Take the messages of an uncompressed chunk cut by the end of the file; returns
        the file offset where reading stopped: the first record inside the chunk that is
        cut short, or the cut record at ``pos`` when nothing in it can be read."""
        if win.end - pos < 9 or win.buf[pos] != OP.CHUNK:
            return win.base + pos
        raw = win.buf[pos:].tobytes()
        part = _Part("partial", win.base + pos, len(raw), 0, 0)
        loaded = self._load_bytes(raw, part, scan=True)
        if loaded is None:
            return part.offset
        buf, chan, t = loaded[:3]
        if t.shape[0]:
            self._add_times(chan, t)
            self._parts.append(
                _Part("partial", part.offset, part.length, int(t.min()), int(t.max()))
            )
        # the records end where the chunk was cut: ``buf`` is the tail of ``raw``
        _, _, _, stop, _ = _walk_all(buf)
        return part.offset + len(raw) - buf.shape[0] + stop

    def _make_streams(self) -> list[StreamInfo]:
        streams: dict[str, StreamInfo] = {}
        for cid in sorted(self._channels):
            ch = self._channels[cid]
            schema = self._schemas.get(ch.schema_id)
            msgtype = _normalize_type(schema.name) if schema else ""
            if schema and schema.encoding in ("ros2msg", "ros1msg", "ros2idl"):
                try:
                    register_definition(msgtype, schema.data.decode(), schema.encoding)
                except (DecodeError, UnicodeDecodeError) as exc:
                    self._warn(f"{str(self.path)!r}: schema of {ch.topic!r} not usable: {exc}")
            count, start, end = self._stats.get(cid, [0, 0, 0])
            name = ch.topic
            have = streams.get(name)
            if have is not None and have.msgtype != msgtype:
                name = f"{ch.topic}#{cid}"
                have = None
            if have is not None:
                start = min(start, have.start_ns) if count else have.start_ns
                end = max(end, have.end_ns)
                count += have.count
            streams[name] = StreamInfo(
                name=name,
                msgtype=msgtype,
                kind=kind_of_msgtype(msgtype),
                source=str(self.path),
                count=count,
                start_ns=start,
                end_ns=end,
                serialization=_SERIALIZATION.get(ch.message_encoding, ch.message_encoding),
            )
            self._stream_of_channel[cid] = name
        unknown = sum(v[0] for k, v in self._stats.items() if k not in self._channels)
        self._count_skip("unknown_channel", unknown)
        return list(streams.values())

    # -- messages ----------------------------------------------------------------------

    def _load(self, f: BufferedIOBase, part: _Part) -> tuple[np.ndarray, ...] | None:
        f.seek(part.offset)
        raw = f.read(part.length)
        if len(raw) < part.length:
            self._truncated(part.offset + len(raw), "MCAP chunk cut short")
            return None
        return self._load_bytes(raw, part)

    def _load_bytes(
        self, raw: bytes, part: _Part, scan: bool = False
    ) -> tuple[np.ndarray, ...] | None:
        """Messages of a part: (buf, channel, log time, data offset, data length)."""
        if part.kind == "region":
            buf = np.frombuffer(raw, np.uint8)
        else:
            try:
                header = parse_chunk_header(raw[9:]) if part.kind == "chunk" else None
                if header is not None:
                    start = 9 + header.records_offset
                    records = raw[start : start + header.records_length]
                    buf = np.frombuffer(
                        decompress(records, header.compression, header.uncompressed_size), np.uint8
                    )
                else:
                    buf = self._partial_records(raw)
            except (struct.error, ValueError) as exc:
                self._corrupt_chunk(part.offset, str(exc))
                return None
        ops, bodies, lengths, _, status = _walk_all(buf)
        if part.kind == "chunk" and status != END:
            self._corrupt_chunk(part.offset, "its records end inside a record; complete ones kept")
        if scan:
            for i in np.flatnonzero((ops == OP.SCHEMA) | (ops == OP.CHANNEL)).tolist():
                b, n = int(bodies[i]), int(lengths[i])
                self._scan_meta(int(ops[i]), buf[b : b + n].tobytes(), part.offset)
        m = ops == OP.MESSAGE
        chan, times, off, ln = message_fields(buf, bodies[m], lengths[m])
        return buf, chan, times, off, ln

    def _corrupt_chunk(self, offset: int, why: str) -> None:
        """Count a damaged chunk once, however many passes meet it."""
        if offset not in self._corrupt:
            self._corrupt.add(offset)
            self._count_skip("corrupt_chunk")
            self._warn(f"{str(self.path)!r}: MCAP chunk at byte {offset} skipped: {why}")

    @staticmethod
    def _partial_records(raw: bytes) -> np.ndarray:
        body = raw[9:]
        if len(body) < 28 + 4:
            raise ValueError("chunk header cut")
        (clen,) = struct.unpack_from("<I", body, 28)
        compression = body[32 : 32 + clen]
        if len(body) < 32 + clen + 8 or compression != b"":
            raise ValueError("compressed chunk cut: its messages cannot be recovered")
        return np.frombuffer(body[32 + clen + 8 :], np.uint8)

    def _windows(self, names: list[str]) -> Iterator[MessageWindow]:
        index_of = {name: i for i, name in enumerate(names)}
        lookup = np.full(65536, -1, np.int32)
        for cid, name in self._stream_of_channel.items():
            if name in index_of:
                lookup[cid] = index_of[name]
        parts = sorted(self._parts, key=lambda p: (p.start_ns, p.offset))
        with self.path.open("rb") as f:
            k = 0
            while k < len(parts):
                cluster = [parts[k]]
                cluster_end = parts[k].end_ns
                k += 1
                while k < len(parts) and parts[k].start_ns < cluster_end:
                    cluster.append(parts[k])
                    cluster_end = max(cluster_end, parts[k].end_ns)
                    k += 1
                window = self._cluster_window(f, cluster, lookup)
                if window is not None:
                    yield window

    def _cluster_window(
        self, f: BufferedIOBase, cluster: list[_Part], lookup: np.ndarray
    ) -> MessageWindow | None:
        bufs, offs, lens, times, streams = [], [], [], [], []
        base = 0
        for part in sorted(cluster, key=lambda p: p.offset):
            loaded = self._load(f, part)
            if loaded is None:
                continue
            buf, chan, t, off, ln = loaded
            valid = chan >= 0
            sidx = np.where(valid, lookup[np.where(valid, chan, 0)], -1)
            keep = sidx >= 0
            if not keep.any():
                continue
            bufs.append(buf)
            offs.append(off[keep] + base)
            lens.append(ln[keep])
            times.append(t[keep])
            streams.append(sidx[keep])
            base += buf.shape[0]
        if not bufs:
            return None
        buf = bufs[0] if len(bufs) == 1 else np.concatenate(bufs)
        time_ns = np.concatenate(times)
        order = np.argsort(time_ns, kind="stable")
        return MessageWindow(
            buf,
            np.concatenate(offs)[order],
            np.concatenate(lens)[order],
            time_ns[order],
            np.concatenate(streams)[order].astype(np.int32),
        )
