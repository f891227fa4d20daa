"""A recording: the logs of one drive (files recorded together), merged by time."""

from __future__ import annotations

import dataclasses
import heapq
from collections.abc import Collection, Iterator, Sequence
from pathlib import Path

from rdbev_data.errors import SourceError, UnsupportedFormatError
from rdbev_data.records import DatagramBatch, RawMessage, StreamInfo

from ._base import BatchSource, LogNotFoundError, LogReader
from ._registry import detect_format, open_log

__all__ = ["Recording", "open_recording"]


class Recording(BatchSource):
    """Several logs read as one: stream names are unique (a name two logs share is
    prefixed with the file name, ``"radar.pcap:udp:55555"``), messages and batches
    come merged in time order."""

    def __init__(self, sources: list[LogReader], ignored: list[str] | None = None) -> None:
        if not sources:
            raise SourceError("a recording needs at least one log; none was given")
        self.sources = list(sources)
        self.ignored = list(ignored or [])  # "path: reason" of folder entries not read
        self._routes: dict[str, tuple[int, str]] | None = None
        self._infos: list[StreamInfo] = []

    def _route(self) -> dict[str, tuple[int, str]]:
        if self._routes is None:
            per_source = [src.streams() for src in self.sources]
            seen: dict[str, int] = {}
            for infos in per_source:
                for s in infos:
                    seen[s.name] = seen.get(s.name, 0) + 1
            self._routes, self._infos = {}, []
            for k, (src, infos) in enumerate(zip(self.sources, per_source, strict=True)):
                for s in infos:
                    name = f"{src.path.name}:{s.name}" if seen[s.name] > 1 else s.name
                    if name in self._routes:
                        name = f"{src.path}:{s.name}"
                    self._routes[name] = (k, s.name)
                    self._infos.append(dataclasses.replace(s, name=name))
        return self._routes

    def streams(self) -> list[StreamInfo]:
        self._route()
        return list(self._infos)

    def _select(self, streams: Collection[str] | None) -> dict[int, dict[str, str]]:
        routes = self._route()
        if isinstance(streams, str):
            streams = [streams]
        wanted = list(routes) if streams is None else list(streams)
        missing = [s for s in wanted if s not in routes]
        if missing:
            raise SourceError(
                f"no stream {missing[0]!r} in the recording; streams are {sorted(routes)!r}"
            )
        per: dict[int, dict[str, str]] = {}
        for name in wanted:
            k, inner = routes[name]
            per.setdefault(k, {})[inner] = name
        return per

    def messages(self, streams: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Messages of every log merged by ``time_ns`` (ties: in the order of the logs)."""
        per = self._select(streams)

        def renamed(k: int, names: dict[str, str]) -> Iterator[RawMessage]:
            same = all(a == b for a, b in names.items())
            for m in self.sources[k].messages(list(names)):
                yield m if same else RawMessage(names[m.stream], m.time_ns, m.payload)

        return heapq.merge(
            *(renamed(k, n) for k, n in sorted(per.items())), key=lambda m: m.time_ns
        )

    def _batches(
        self, streams: Collection[str], max_datagrams: int, payload_field: str
    ) -> Iterator[DatagramBatch]:
        """Batches of every log merged by the time of their first datagram."""
        per = self._select(streams)

        def renamed(k: int, names: dict[str, str]) -> Iterator[DatagramBatch]:
            for b in self.sources[k].datagram_batches(
                list(names), max_datagrams, payload_field=payload_field
            ):
                b.stream = names[b.stream]
                yield b

        return heapq.merge(
            *(renamed(k, n) for k, n in sorted(per.items())), key=lambda b: int(b.time_ns[0])
        )

    def report(self) -> dict[str, object]:
        """What was skipped, warned about or cut short, per log (for the ingest report)."""
        return {
            "sources": [
                {
                    "path": str(s.path),
                    "format": s.format,
                    "size_bytes": s.size_bytes,
                    "skipped": dict(s.skipped),
                    "warnings": list(s.warnings),
                    "truncated_at": s.truncated_at,
                }
                for s in self.sources
            ],
            "ignored": list(self.ignored),
        }

    def close(self) -> None:
        for s in self.sources:
            s.close()


def _folder_logs(folder: Path, strict: bool) -> tuple[list[LogReader], list[str]]:
    readers: list[LogReader] = []
    ignored: list[str] = []
    for entry in sorted(folder.iterdir()):
        if entry.name.startswith("."):
            ignored.append(f"{entry}: hidden")
            continue
        try:
            detect_format(entry)
        except UnsupportedFormatError:
            what = "folder without metadata.yaml" if entry.is_dir() else "not a log"
            ignored.append(f"{entry}: {what}")
            continue
        except SourceError as exc:  # e.g. an empty file beside the logs
            ignored.append(f"{entry}: {exc}")
            continue
        readers.append(open_log(entry, strict=strict))
    return readers, ignored


def open_recording(paths: Sequence[str | Path] | str | Path, *, strict: bool = False) -> Recording:
    """Open log files and folders as one recording.

    A folder is a ROS 2 bag when it holds ``metadata.yaml``; otherwise a folder of logs
    recorded together (``radar.pcap`` beside ``lidar.mcap``): every log file in it is
    read, other entries are listed in :attr:`Recording.ignored`.
    """
    if isinstance(paths, (str, Path)):
        paths = [paths]
    readers: list[LogReader] = []
    ignored: list[str] = []
    for p in map(Path, paths):
        if not p.exists():
            raise LogNotFoundError(f"{str(p)!r}: no such file or folder; check the path")
        if p.is_dir() and not (p / "metadata.yaml").is_file():
            found, skipped = _folder_logs(p, strict)
            if not found:
                raise SourceError(
                    f"{str(p)!r}: the folder holds no log file "
                    f"(pcap, pcapng, bag, db3, mcap, ROS 2 bag folders); found {len(skipped)} other entries"
                )
            readers.extend(found)
            ignored.extend(skipped)
        else:
            readers.append(open_log(p, strict=strict))
    if not readers:
        raise SourceError("open_recording() needs at least one path")
    return Recording(readers, ignored)
