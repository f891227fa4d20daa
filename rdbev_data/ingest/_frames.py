"""Decoded frame streams of one recording: radar cube frames and LiDAR scans.

Each iterator yields frames in the order the log delivers them, numbered by an
ordinal that is the same on every pass over the log, so pass 1 (times only) and
pass 2 (write) agree on which frame is which.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import DecodeError, SourceError
from ..records import CubeFrame, LidarFrame, StreamKind
from ._select import StreamSelection

if TYPE_CHECKING:
    from ..radar import FrameTimes

_STAMP = struct.Struct("<iI")


def header_stamp_ns(cdr: bytes | memoryview) -> int:
    """The ``std_msgs/Header`` stamp of a CDR message whose first field is a header."""
    if len(cdr) < 12:
        return -1
    sec, nsec = _STAMP.unpack_from(cdr, 4)
    return sec * 1_000_000_000 + nsec


@dataclass
class DecodeCounts:
    """What pass 2 decoding dropped, by reason."""

    lidar_decode_errors: int = 0
    lidar_nonfinite_points: int = 0
    radar_decode_errors: int = 0
    first_errors: list[str] = field(default_factory=list)

    def note(self, text: str) -> None:
        if len(self.first_errors) < 5:
            self.first_errors.append(text)


def iter_radar_frames(
    recording: Any,
    selection: StreamSelection,
    *,
    keep_incomplete: bool,
    payload_field: str = "payload",
    counts: DecodeCounts | None = None,
    assembler_out: list[Any] | None = None,
) -> Iterator[CubeFrame]:
    """Radar frames of a recording, from SMS datagrams or assembled cube messages."""
    from ..radar import CubeAssembler, decode_radar_cube_msg

    names = [s.name for s in selection.radar]
    if selection.radar_kind == StreamKind.RADAR_CUBE:
        for msg in recording.messages(names):
            try:
                yield decode_radar_cube_msg(bytes(msg.payload), msg.time_ns)
            except DecodeError as exc:
                if counts is not None:
                    counts.radar_decode_errors += 1
                    counts.note(f"{msg.stream} at t={msg.time_ns}: {exc}")
        return
    assembler = CubeAssembler(keep_incomplete=keep_incomplete)
    if assembler_out is not None:
        assembler_out.append(assembler)
    kwargs = {} if payload_field == "payload" else {"payload_field": payload_field}
    for batch in recording.datagram_batches(names, **kwargs):
        yield from assembler.feed(batch)
    yield from assembler.flush()


def iter_radar_times(
    recording: Any,
    selection: StreamSelection,
    *,
    keep_incomplete: bool,
    payload_field: str = "payload",
    assembler_out: list[Any] | None = None,
) -> Iterator[CubeFrame | FrameTimes]:
    """The frames :func:`iter_radar_frames` yields, in the same order, as their times
    only where that saves work: SMS datagrams are assembled without decoding a cube
    (which was about a third of pass 1's radar time)."""
    from ..radar import CubeAssembler

    if selection.radar_kind == StreamKind.RADAR_CUBE:
        yield from iter_radar_frames(
            recording, selection, keep_incomplete=keep_incomplete, payload_field=payload_field
        )
        return
    assembler = CubeAssembler(keep_incomplete=keep_incomplete, times_only=True)
    if assembler_out is not None:
        assembler_out.append(assembler)
    names = [s.name for s in selection.radar]
    kwargs = {} if payload_field == "payload" else {"payload_field": payload_field}
    for batch in recording.datagram_batches(names, **kwargs):
        yield from assembler.feed_times(batch)
    yield from assembler.flush_times()


def iter_lidar_frames(
    recording: Any, selection: StreamSelection, counts: DecodeCounts | None = None
) -> Iterator[tuple[int, LidarFrame | None]]:
    """(ordinal, frame) per LiDAR message; frame is None when it could not be decoded
    (counted in ``counts``), so ordinals stay aligned with the times of pass 1."""
    from ..lidar import decode_lidar

    stream = selection.lidar
    for ordinal, msg in enumerate(recording.messages([stream.name])):
        try:
            frame = decode_lidar(stream.msgtype, bytes(msg.payload), msg.time_ns)
        except DecodeError as exc:
            if counts is not None:
                counts.lidar_decode_errors += 1
                counts.note(f"{stream.name} message {ordinal} at t={msg.time_ns}: {exc}")
            yield ordinal, None
            continue
        if counts is not None:
            counts.lidar_nonfinite_points += frame.dropped_nonfinite
        yield ordinal, frame


def radar_time(frame: CubeFrame | FrameTimes, time_source: str) -> int:
    if time_source == "header":
        if frame.header_stamp_ns < 0:
            raise SourceError(
                "radar frames carry no header stamp (capture datagrams have none); "
                "use --time-source receive"
            )
        return frame.header_stamp_ns
    return frame.time_ns


@dataclass
class TimeScan:
    """Pass 1 result: frame times per stream, by ordinal."""

    radar_time_ns: np.ndarray
    lidar_time_ns: np.ndarray
    radar_frames_complete: int
    radar_frames_incomplete_kept: int
    assembler_stats: dict[str, Any]


def scan_times(
    recording: Any,
    selection: StreamSelection,
    *,
    time_source: str,
    keep_incomplete: bool,
    payload_field: str = "payload",
) -> TimeScan:
    """Pass 1: every frame's time, without decoding cubes or points."""
    radar_times: list[int] = []
    complete = incomplete = 0
    assemblers: list[Any] = []
    for frame in iter_radar_times(
        recording,
        selection,
        keep_incomplete=keep_incomplete,
        payload_field=payload_field,
        assembler_out=assemblers,
    ):
        radar_times.append(radar_time(frame, time_source))
        if frame.complete:
            complete += 1
        else:
            incomplete += 1
    lidar_times: list[int] = []
    for msg in recording.messages([selection.lidar.name]):
        lidar_times.append(header_stamp_ns(msg.payload) if time_source == "header" else msg.time_ns)
    stats = assemblers[0].stats.to_dict() if assemblers else {}
    return TimeScan(
        radar_time_ns=np.asarray(radar_times, dtype=np.int64),
        lidar_time_ns=np.asarray(lidar_times, dtype=np.int64),
        radar_frames_complete=complete,
        radar_frames_incomplete_kept=incomplete,
        assembler_stats=stats,
    )
