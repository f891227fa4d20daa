"""The reader protocol, the errors of this package and the bookkeeping every reader shares.

Every reader reports what it could not deliver instead of dropping it silently:
``skipped`` counts records/datagrams left out by reason, ``warnings`` holds one line per
problem (truncation, missing timestamps, ...), and ``truncated_at`` is the byte offset
where reading stopped early (``None`` when the file was read to its end).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import ClassVar, Protocol, Self, runtime_checkable

from rdbev_data.errors import SourceError
from rdbev_data.records import DatagramBatch, RawMessage, StreamInfo

__all__ = [
    "BatchSource",
    "Closeable",
    "LogNotFoundError",
    "LogReader",
    "LogWriteError",
    "ReaderBase",
    "TruncatedLogError",
    "parse_max_datagrams",
    "read_head",
]


class LogNotFoundError(SourceError, FileNotFoundError):
    """A log path does not exist."""


class LogWriteError(SourceError, ValueError):
    """A log cannot be written as asked (bad format, stream, time or payload)."""


class TruncatedLogError(SourceError):
    """A log ends inside a record (raised only by readers opened with ``strict=True``)."""

    def __init__(self, message: str, offset: int) -> None:
        super().__init__(message)
        self.offset = offset


@runtime_checkable
class LogReader(Protocol):
    """What every log reader offers; a new container is one class and one registry line."""

    format: ClassVar[str]
    path: Path
    size_bytes: int
    skipped: dict[str, int]
    warnings: list[str]
    truncated_at: int | None

    def streams(self) -> list[StreamInfo]:
        """Every stream of the log with message count and time span."""
        ...

    def messages(self, streams: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Messages of ``streams`` (all when ``None``) in log-time order, CDR payloads."""
        ...

    def datagram_batches(
        self,
        streams: Collection[str],
        max_datagrams: int = 8192,
        *,
        payload_field: str = "payload",
    ) -> Iterator[DatagramBatch]:
        """Datagrams of ``streams`` packed into batches of at most ``max_datagrams``."""
        ...

    def close(self) -> None:
        """Release open files (readers open files per iteration; this is cheap)."""
        ...


def parse_max_datagrams(value: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ValueError(f"max_datagrams must be a positive int, got {value!r}")
    return value


def read_head(path: Path, n: int) -> bytes:
    """The first ``n`` bytes of the file ``path`` (fewer when it is shorter); an empty
    file is a :class:`SourceError`."""
    with path.open("rb") as f:
        head = f.read(n)
    if not head:
        raise SourceError(f"{str(path)!r}: the file is empty; nothing to read")
    return head


class Closeable:
    """Closed at the end of a ``with`` block: ``__exit__`` calls :meth:`close`."""

    def close(self) -> None:
        return None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class BatchSource(Closeable, ABC):
    """What readers and recordings share: :meth:`datagram_batches` checks
    ``max_datagrams`` when called, then leaves the batching to :meth:`_batches`, which
    each concrete reader and :class:`~rdbev_data.sources.Recording` implements."""

    def datagram_batches(
        self,
        streams: Collection[str],
        max_datagrams: int = 8192,
        *,
        payload_field: str = "payload",
    ) -> Iterator[DatagramBatch]:
        """Datagrams of ``streams`` packed into batches of at most ``max_datagrams``."""
        return self._batches(streams, parse_max_datagrams(max_datagrams), payload_field)

    @abstractmethod
    def _batches(
        self, streams: Collection[str], max_datagrams: int, payload_field: str
    ) -> Iterator[DatagramBatch]:
        """Datagrams of ``streams`` in batches of at most ``max_datagrams`` (checked)."""


class ReaderBase(BatchSource):
    """Shared state of the readers: path, size, skip counts, warnings, truncation."""

    format: ClassVar[str] = ""
    extensions: ClassVar[tuple[str, ...]] = ()
    magics: ClassVar[tuple[bytes, ...]] = ()

    def __init__(self, path: str | Path, *, strict: bool = False) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise LogNotFoundError(f"{str(self.path)!r}: no such file or folder; check the path")
        self.size_bytes = _size_of(self.path)
        self.strict = strict
        self.skipped: dict[str, int] = {}
        self.warnings: list[str] = []
        self.truncated_at: int | None = None
        self._streams: list[StreamInfo] | None = None

    @classmethod
    def sniff(cls, path: Path, head: bytes) -> bool:
        """True when ``head`` (the first bytes of the file) identifies this format."""
        return any(head.startswith(m) for m in cls.magics)

    def streams(self) -> list[StreamInfo]:
        if self._streams is None:
            self._streams = self._scan()
        return list(self._streams)

    def _scan(self) -> list[StreamInfo]:
        raise NotImplementedError

    def messages(self, streams: Collection[str] | None = None) -> Iterator[RawMessage]:
        raise NotImplementedError

    def _stream_map(self, streams: Collection[str] | None) -> dict[str, StreamInfo]:
        known = {s.name: s for s in self.streams()}
        if streams is None:
            return known
        if isinstance(streams, str):
            streams = [streams]
        missing = sorted(set(streams) - known.keys())
        if missing:
            raise SourceError(
                f"{str(self.path)!r}: no stream {missing[0]!r}; streams are {sorted(known)!r}"
            )
        return {name: known[name] for name in streams}

    def _count_skip(self, reason: str, n: int = 1) -> None:
        if n:
            self.skipped[reason] = self.skipped.get(reason, 0) + int(n)

    def _warn(self, line: str) -> None:
        if line not in self.warnings:
            self.warnings.append(line)

    def _truncated(self, offset: int, what: str) -> None:
        """Record that reading stopped at ``offset``; raise in strict mode."""
        line = (
            f"{str(self.path)!r}: {what} at byte {offset} of {self.size_bytes}; "
            "everything before it was read (the file is probably cut short: re-copy it "
            "or re-record)"
        )
        if self.truncated_at is None or offset < self.truncated_at:
            self.truncated_at = offset
        self._warn(line)
        if self.strict:
            raise TruncatedLogError(line, offset)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.path)!r})"


def _size_of(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.iterdir() if p.is_file())
    return path.stat().st_size
