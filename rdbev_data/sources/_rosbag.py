"""ROS bags through rosbags: ROS 1 ``.bag`` and ROS 2 bags (directory or ``.db3`` file).

rosbags reads the containers; this module adds per-topic time spans (sqlite queries,
the rosbag1 index, or the MCAP reader of this package for ``.mcap`` storage files),
registration of embedded message definitions, and clear errors.  ROS 2 bags whose
``metadata.yaml`` has an empty ``serialization_format`` (old rosbag2 versions, e.g. the
nebula VLS-128 test bag) are opened through their storage files directly.
"""

from __future__ import annotations

import dataclasses
import heapq
import sqlite3
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, ExitStack, contextmanager
from pathlib import Path
from typing import Any, TypeVar

from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.rosbag1 import Reader as Bag1Reader
from rosbags.rosbag2 import Reader as Bag2Reader

from rdbev_data.errors import DecodeError, SourceError, UnsupportedFormatError
from rdbev_data.records import StreamInfo

from ._base import read_head
from ._kinds import kind_of_msgtype
from ._mcap import McapLogReader
from ._messages import MessageReaderBase

__all__ = ["Rosbag1Reader", "Rosbag2Reader"]

ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
_ENCODING = {MessageDefinitionFormat.MSG: "ros2msg", MessageDefinitionFormat.IDL: "ros2idl"}


def _register(msgtype: str, text: str, encoding: str, reader: MessageReaderBase) -> None:
    from ._typestore import register_definition

    try:
        register_definition(msgtype, text, encoding)
    except DecodeError as exc:
        reader._warn(f"{str(reader.path)!r}: definition of {msgtype!r} not usable: {exc}")


_Bag = TypeVar("_Bag", Bag1Reader, Bag2Reader)


@contextmanager
def _opened(make: Callable[[Path], _Bag], path: Path, what: str, hint: str) -> Iterator[_Bag]:
    """The rosbags reader ``make(path)``, open, closed on exit; failing to open it is a
    :class:`SourceError` naming ``what`` could not be read, with ``hint`` on what to do."""
    try:
        bag = make(path)
        bag.open()
    except Exception as exc:  # rosbags ReaderError; struct, Unicode, apsw, YAML errors on damage
        raise SourceError(
            f"{str(path)!r}: rosbags cannot read this {what} ({exc}); {hint}"
        ) from exc
    try:
        yield bag
    finally:
        bag.close()


def _group_streams(
    reader: MessageReaderBase,
    connections: list[Connection],
    spans: dict[str, tuple[int, int, int]],
    serialization: str,
) -> list[StreamInfo]:
    """One stream per topic (connections of one topic are merged)."""
    types: dict[str, str] = {}
    for c in connections:
        if types.setdefault(c.topic, c.msgtype) != c.msgtype:
            reader._warn(
                f"{str(reader.path)!r}: topic {c.topic!r} carries both {types[c.topic]!r} and "
                f"{c.msgtype!r}; read as {types[c.topic]!r}"
            )
    out = []
    for topic, msgtype in types.items():
        count, start, end = spans.get(topic, (0, 0, 0))
        out.append(
            StreamInfo(
                name=topic,
                msgtype=msgtype,
                kind=kind_of_msgtype(msgtype),
                source=str(reader.path),
                count=count,
                start_ns=start,
                end_ns=end,
                serialization=serialization,
            )
        )
    return out


def _merge_span(
    spans: dict[str, tuple[int, int, int]], topic: str, span: tuple[int, int, int]
) -> None:
    if span[0] == 0:
        spans.setdefault(topic, (0, 0, 0))
        return
    have = spans.get(topic)
    if have is None or have[0] == 0:
        spans[topic] = span
    else:
        spans[topic] = (have[0] + span[0], min(have[1], span[1]), max(have[2], span[2]))


class Rosbag1Reader(MessageReaderBase):
    """A ROS 1 bag (format 2.0); messages are converted to CDR by :meth:`messages`."""

    format = "rosbag1"
    extensions = (".bag",)
    magics = (ROSBAG1_MAGIC,)

    def __init__(self, path: str | Path, *, strict: bool = False) -> None:
        super().__init__(path, strict=strict)
        head = read_head(self.path, len(ROSBAG1_MAGIC))
        if head != ROSBAG1_MAGIC:
            raise UnsupportedFormatError(
                f"{str(self.path)!r}: not a ROS 1 bag (starts with {head[:13]!r} at byte 0); "
                "expected '#ROSBAG V2.0'"
            )
        with self._open():
            pass

    def _open(self) -> AbstractContextManager[Bag1Reader]:
        return _opened(
            Bag1Reader,
            self.path,
            "ROS 1 bag",
            "it is probably cut short or unindexed: run 'rosbag reindex' on it and retry",
        )

    def _scan(self) -> list[StreamInfo]:
        with self._open() as bag:
            spans: dict[str, tuple[int, int, int]] = {}
            for c in bag.connections:
                _register(c.msgtype, c.msgdef.data, "ros1msg", self)
                index = bag.indexes.get(c.id, [])
                span = (len(index), index[0].time, index[-1].time) if index else (0, 0, 0)
                _merge_span(spans, c.topic, span)
            return _group_streams(self, list(bag.connections), spans, "ros1")

    def _iter_raw(self, names: list[str]) -> Iterator[tuple[int, int, bytes | memoryview]]:
        index_of = {n: i for i, n in enumerate(names)}
        with self._open() as bag:
            conns = [c for c in bag.connections if c.topic in index_of]
            if not conns:
                return
            try:
                for conn, time_ns, data in bag.messages(conns):
                    yield index_of[conn.topic], time_ns, data
            except Exception as exc:  # damaged chunk in the middle of the bag
                raise SourceError(
                    f"{str(self.path)!r}: reading stopped inside the bag ({exc}); the file is "
                    "damaged: re-copy it or run 'rosbag check' on it"
                ) from exc


class Rosbag2Reader(MessageReaderBase):
    """A ROS 2 bag: a directory with ``metadata.yaml``, or one ``.db3`` storage file."""

    format = "rosbag2"
    extensions = (".db3",)
    magics = (SQLITE_MAGIC,)

    @classmethod
    def sniff(cls, path: Path, head: bytes) -> bool:
        if path.is_dir():
            return (path / "metadata.yaml").is_file()
        return head.startswith(SQLITE_MAGIC)

    def __init__(self, path: str | Path, *, strict: bool = False) -> None:
        super().__init__(path, strict=strict)
        if self.path.is_dir():
            if not (self.path / "metadata.yaml").is_file():
                raise UnsupportedFormatError(
                    f"{str(self.path)!r}: a folder without metadata.yaml is not a ROS 2 bag; "
                    "open it with open_recording() to read the files inside"
                )
        else:
            head = read_head(self.path, len(SQLITE_MAGIC))
            if head != SQLITE_MAGIC:
                raise UnsupportedFormatError(
                    f"{str(self.path)!r}: not a ROS 2 sqlite3 bag (starts with {head!r} at "
                    "byte 0); expected 'SQLite format 3'"
                )
        self._parts = [self.path]
        self._mcaps: list[McapLogReader] = []
        try:
            with self._open(self.path):
                pass
        except SourceError as exc:
            if not self.path.is_dir():
                raise
            self._fall_back(exc)

    def _fall_back(self, exc: SourceError) -> None:
        """Read the storage files of a bag rosbags refuses: old metadata without a
        serialization format, or MCAP storage cut short (read by the MCAP reader here,
        which keeps every message before the cut)."""
        files = sorted(
            p for p in self.path.iterdir() if p.suffix in (".db3", ".mcap") and p.is_file()
        )
        if not files:
            raise exc
        if "Serialization format" in str(exc):
            self._parts = files
            for part in self._parts:
                with self._open(part):
                    pass
            why = "metadata.yaml has no usable serialization_format"
        elif all(p.suffix == ".mcap" for p in files):
            self._parts = []
            self._mcaps = [McapLogReader(p, strict=self.strict) for p in files]
            why = f"rosbags cannot read it ({exc.__cause__ or exc})"
        else:
            raise exc
        self._warn(
            f"{str(self.path)!r}: {why}; read its {len(files)} storage files directly (CDR assumed)"
        )

    def _absorb(self) -> None:
        """Take over what the MCAP storage readers found (truncation, skips, warnings)."""
        for r in self._mcaps:
            for line in r.warnings:
                self._warn(line)
            if r.truncated_at is not None:
                self.truncated_at = r.truncated_at
            for k, v in r.skipped.items():
                self.skipped[k] = max(self.skipped.get(k, 0), v)

    def _open(self, part: Path) -> AbstractContextManager[Bag2Reader]:
        return _opened(
            Bag2Reader,
            part,
            "ROS 2 bag",
            "if it is cut short, re-copy it; for a bare .mcap storage file open the file itself",
        )

    def _scan(self) -> list[StreamInfo]:
        if self._mcaps:
            return self._scan_mcaps()
        spans: dict[str, tuple[int, int, int]] = {}
        connections: list[Connection] = []
        for part in self._parts:
            with self._open(part) as bag:
                conns = list(bag.connections)
                connections.extend(conns)
                for c in conns:
                    if c.msgdef.format in _ENCODING:
                        _register(c.msgtype, c.msgdef.data, _ENCODING[c.msgdef.format], self)
                for topic, span in self._spans(bag, conns).items():
                    _merge_span(spans, topic, span)
        return _group_streams(self, connections, spans, "cdr")

    def _scan_mcaps(self) -> list[StreamInfo]:
        merged: dict[str, StreamInfo] = {}
        for r in self._mcaps:
            for st in r.streams():
                have = merged.get(st.name)
                if have is None or have.count == 0:
                    merged[st.name] = dataclasses.replace(st, source=str(self.path))
                elif st.count:
                    merged[st.name] = dataclasses.replace(
                        have,
                        count=have.count + st.count,
                        start_ns=min(have.start_ns, st.start_ns),
                        end_ns=max(have.end_ns, st.end_ns),
                    )
        self._absorb()
        return list(merged.values())

    def _spans(self, bag: Bag2Reader, conns: list[Connection]) -> dict[str, tuple[int, int, int]]:
        """Per-topic (count, first, last) log time, without reading message data."""
        storage: Any = bag.storage
        files = [s.path for s in getattr(storage, "storages", [storage])]
        spans: dict[str, tuple[int, int, int]] = {}
        try:
            for f in files:
                for topic, span in (
                    _sqlite_spans(f) if Path(f).suffix == ".db3" else _mcap_spans(f)
                ).items():
                    _merge_span(spans, topic, span)
        except (sqlite3.Error, SourceError):
            spans = {}
            for conn, time_ns, _ in self._guard(bag.messages(conns)):
                _merge_span(spans, conn.topic, (1, time_ns, time_ns))
        return spans

    def _guard(self, items: Iterator[Any]) -> Iterator[Any]:
        try:
            yield from items
        except SourceError:
            raise
        except Exception as exc:  # apsw / rosbags errors on a damaged storage file
            raise SourceError(
                f"{str(self.path)!r}: reading stopped inside the bag ({exc}); the storage "
                "file is damaged: re-copy it"
            ) from exc

    def _iter_raw(self, names: list[str]) -> Iterator[tuple[int, int, bytes | memoryview]]:
        index_of = {n: i for i, n in enumerate(names)}
        if self._mcaps:
            yield from self._iter_mcaps(names, index_of)
            return
        with ExitStack() as stack:
            sources = []
            for part in self._parts:
                bag = stack.enter_context(self._open(part))
                conns = [c for c in bag.connections if c.topic in index_of]
                if conns:
                    sources.append(
                        (
                            (time_ns, index_of[c.topic], data)
                            for c, time_ns, data in bag.messages(conns)
                        )
                    )
            for time_ns, si, data in self._guard(heapq.merge(*sources, key=lambda x: x[0])):
                yield si, time_ns, data

    def _iter_mcaps(
        self, names: list[str], index_of: dict[str, int]
    ) -> Iterator[tuple[int, int, bytes | memoryview]]:
        sources = []
        for r in self._mcaps:
            have = [n for n in names if n in {s.name for s in r.streams()}]
            if have:
                sources.append((t, index_of[have[si]], data) for si, t, data in r._iter_raw(have))
        try:
            for time_ns, si, data in heapq.merge(*sources, key=lambda x: x[0]):
                yield si, time_ns, data
        finally:
            self._absorb()


def _sqlite_spans(path: str | Path) -> dict[str, tuple[int, int, int]]:
    con = sqlite3.connect(f"file:{path}?mode=ro&immutable=1", uri=True)
    try:
        rows = con.execute(
            "SELECT topics.name, COUNT(messages.id), MIN(messages.timestamp), "
            "MAX(messages.timestamp) FROM topics LEFT JOIN messages "
            "ON messages.topic_id = topics.id GROUP BY topics.id"
        ).fetchall()
    finally:
        con.close()
    return {name: (n, lo or 0, hi or 0) for name, n, lo, hi in rows}


def _mcap_spans(path: str | Path) -> dict[str, tuple[int, int, int]]:
    with McapLogReader(path) as reader:
        return {s.name: (s.count, s.start_ns, s.end_ns) for s in reader.streams()}
