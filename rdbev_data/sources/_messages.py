"""What the bag and MCAP readers share: messages in time order and datagram batches.

A message reader yields :class:`MessageWindow` s (many serialized messages in one
buffer, time-ordered); from them this base builds :class:`RawMessage` s (always CDR:
ROS 1 payloads are converted) and :class:`DatagramBatch` es.  ``ethernet_msgs`` Packet
and Packets payloads are found by offset (:func:`parse_packet_messages`); any other
type with a ``uint8[]`` field is read through the deserializer, naming the field with
``payload_field``.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rdbev_data.errors import DecodeError, SourceError
from rdbev_data.records import DatagramBatch, RawMessage, StreamInfo

from ._base import ReaderBase
from ._cdr import parse_packet_messages
from ._msgdefs import PACKET, PACKETS
from ._typestore import deserialize, get_typestore
from ._udp import gather

__all__ = ["MessageReaderBase", "MessageWindow", "window_from_list"]

WINDOW_MESSAGES = 8192
WINDOW_BYTES = 32 << 20


@dataclass
class MessageWindow:
    """Message i is ``buf[off[i] : off[i] + length[i]]`` of stream ``stream[i]`` (an
    index into the names the window was asked for), logged at ``time_ns[i]``."""

    buf: np.ndarray  # uint8
    off: np.ndarray  # int64 (n,)
    length: np.ndarray  # int64 (n,)
    time_ns: np.ndarray  # int64 (n,), non-decreasing
    stream: np.ndarray  # int32 (n,)


def window_from_list(items: list[tuple[int, int, bytes | memoryview]]) -> MessageWindow:
    """Pack ``(stream index, time_ns, payload)`` items into one window."""
    lengths = np.fromiter((len(x[2]) for x in items), np.int64, len(items))
    off = np.zeros(len(items), np.int64)
    np.cumsum(lengths[:-1], out=off[1:])
    return MessageWindow(
        np.frombuffer(b"".join(x[2] for x in items), np.uint8),
        off,
        lengths,
        np.fromiter((x[1] for x in items), np.int64, len(items)),
        np.fromiter((x[0] for x in items), np.int32, len(items)),
    )


class MessageReaderBase(ReaderBase):
    """Base of bag/MCAP readers; subclasses implement ``_scan`` and one of
    :meth:`_iter_raw` / :meth:`_windows` (each has a default built on the other)."""

    def __init__(self, path: str | Path, *, strict: bool = False) -> None:
        super().__init__(path, strict=strict)
        self._malformed: set[tuple[str, int, int]] = set()

    def _count_malformed(self, info: StreamInfo, time_ns: np.ndarray, why: str) -> None:
        """Count unparseable messages once each (by stream, time and occurrence),
        however many passes meet them."""
        seen: dict[int, int] = {}
        for t in time_ns.tolist():
            seen[t] = seen.get(t, 0) + 1
            self._malformed.add((info.name, t, seen[t]))
        self.skipped["malformed_message"] = len(self._malformed)
        self._warn(
            f"{str(self.path)!r}: {info.msgtype!r} messages on {info.name!r} could not be "
            f"parsed ({why}) and were skipped; skipped['malformed_message'] counts them"
        )

    def _iter_raw(self, names: list[str]) -> Iterator[tuple[int, int, bytes | memoryview]]:
        for w in self._windows(names):
            for i in range(w.off.shape[0]):
                a = int(w.off[i])
                yield int(w.stream[i]), int(w.time_ns[i]), w.buf[a : a + int(w.length[i])].tobytes()

    def _windows(self, names: list[str]) -> Iterator[MessageWindow]:
        items: list[tuple[int, int, bytes | memoryview]] = []
        nbytes = 0
        for item in self._iter_raw(names):
            items.append(item)
            nbytes += len(item[2])
            if len(items) >= WINDOW_MESSAGES or nbytes >= WINDOW_BYTES:
                yield window_from_list(items)
                items, nbytes = [], 0
        if items:
            yield window_from_list(items)

    def _to_cdr(self, info: StreamInfo) -> Callable[[bytes | memoryview], bytes] | None:
        if info.serialization != "ros1":
            return None
        store = get_typestore()

        def convert(data: bytes | memoryview) -> bytes:
            try:
                return bytes(store.ros1_to_cdr(data, info.msgtype))
            except Exception as exc:  # SerdeError, struct.error from generated code
                raise DecodeError(
                    f"{str(self.path)!r}: cannot convert a ROS 1 {info.msgtype!r} message on "
                    f"{info.name!r} to CDR: {exc}; check the bag's message definition"
                ) from exc

        return convert

    def messages(self, streams: Collection[str] | None = None) -> Iterator[RawMessage]:
        infos = self._stream_map(streams)
        names = list(infos)
        convert = [self._to_cdr(infos[n]) for n in names]
        for si, time_ns, data in self._iter_raw(names):
            conv = convert[si]
            yield RawMessage(names[si], time_ns, conv(data) if conv else bytes(data))

    def _batches(
        self, streams: Collection[str], max_datagrams: int, payload_field: str
    ) -> Iterator[DatagramBatch]:
        """Datagrams of Packet/Packets topics (by offset) or of any type with a ``uint8[]``
        field ``payload_field`` (through the deserializer), in batches per stream."""
        infos = self._stream_map(streams)
        names = list(infos)
        for w in self._windows(names):
            batches: list[DatagramBatch] = []
            for si, name in enumerate(names):
                sel = np.flatnonzero(w.stream == si)
                if sel.shape[0]:
                    batches.extend(
                        self._stream_batches(infos[name], w, sel, max_datagrams, payload_field)
                    )
            batches.sort(key=lambda b: int(b.time_ns[0]))
            yield from batches

    def _stream_batches(
        self,
        info: StreamInfo,
        w: MessageWindow,
        sel: np.ndarray,
        max_datagrams: int,
        payload_field: str,
    ) -> Iterator[DatagramBatch]:
        if info.msgtype in (PACKET, PACKETS) and payload_field == "payload":
            pay_off, pay_len, port, stamp, index, ok = parse_packet_messages(
                w.buf,
                w.off[sel],
                w.length[sel],
                info.msgtype == PACKETS,
                info.serialization == "ros1",
            )
            if not ok.all():
                self._count_malformed(info, w.time_ns[sel][~ok], "fields run past the message end")
            buf, time_ns = w.buf, w.time_ns[sel][index]
        else:
            buf, pay_off, pay_len, port, stamp, time_ns = self._generic(info, w, sel, payload_field)
        for a in range(0, pay_off.shape[0], max_datagrams):
            b = slice(a, a + max_datagrams)
            data, offsets = gather(buf, pay_off[b], pay_len[b])
            yield DatagramBatch(
                data=data,
                offsets=offsets,
                time_ns=np.ascontiguousarray(time_ns[b], np.int64),
                udp_port=np.ascontiguousarray(port[b], np.int32),
                stream=info.name,
                header_stamp_ns=np.ascontiguousarray(stamp[b], np.int64),
            )

    def _generic(
        self, info: StreamInfo, w: MessageWindow, sel: np.ndarray, payload_field: str
    ) -> tuple[np.ndarray, ...]:
        convert = self._to_cdr(info)
        payloads: list[bytes] = []
        ports: list[int] = []
        stamps: list[int] = []
        kept: list[int] = []
        bad: list[int] = []
        for i in sel.tolist():
            a = int(w.off[i])
            data = w.buf[a : a + int(w.length[i])].tobytes()
            try:
                msg = deserialize(info.msgtype, convert(data) if convert else data)
            except DecodeError:
                bad.append(i)
                continue
            kept.append(i)
            value = getattr(msg, payload_field, None)
            if value is None:
                fields = sorted(getattr(msg, "__dataclass_fields__", {}))
                raise SourceError(
                    f"{str(self.path)!r}: {info.msgtype!r} on {info.name!r} has no field "
                    f"{payload_field!r}; pass payload_field= one of {fields!r}"
                )
            payloads.append(np.asarray(value, np.uint8).tobytes())
            ports.append(int(getattr(msg, "receiver_port", -1)))
            header = getattr(msg, "header", None)
            stamp = getattr(header, "stamp", None)
            stamps.append(stamp.sec * 1_000_000_000 + stamp.nanosec if stamp is not None else -1)
        if bad:
            self._count_malformed(info, w.time_ns[bad], "the deserializer refused them")
        win = window_from_list([(0, 0, p) for p in payloads])
        return (
            win.buf,
            win.off,
            win.length,
            np.array(ports, np.int32),
            np.array(stamps, np.int64),
            w.time_ns[np.array(kept, np.int64)],
        )
