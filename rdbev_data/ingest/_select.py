"""Which streams of a recording carry the radar and the LiDAR."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ..config import RigConfig
from ..errors import SourceError
from ..records import StreamInfo, StreamKind

RADAR_KINDS = (StreamKind.RADAR_DATAGRAMS, StreamKind.RADAR_CUBE)
LIDAR_KINDS = (StreamKind.LIDAR_POINTS, StreamKind.LIDAR_PACKETS)


@dataclass(frozen=True)
class StreamSelection:
    """The streams ingest reads from one recording."""

    radar: tuple[StreamInfo, ...]
    lidar: StreamInfo

    @property
    def radar_kind(self) -> StreamKind:
        return self.radar[0].kind


def _udp_port(stream: StreamInfo) -> int | None:
    if stream.name.startswith("udp:"):
        try:
            return int(stream.name.split(":", 1)[1])
        except ValueError:
            return None
    return None


def _describe(streams: list[StreamInfo]) -> str:
    if not streams:
        return "none"
    return ", ".join(f"{s.name} ({s.msgtype}, {s.count})" for s in streams)


def select_streams(
    streams: list[StreamInfo],
    rig: RigConfig,
    where: str,
    radar_topics: tuple[str, ...] = (),
    lidar_topics: tuple[str, ...] = (),
) -> StreamSelection:
    """Pick the radar and LiDAR streams by options, then rig, then message type/content.

    Options and rig entries name topics (``/radar/packets``) or UDP streams
    (``udp:55555``); ``rig.radar.udp_ports`` narrows capture streams to those ports.
    """
    radar_names = radar_topics or rig.radar.topics
    lidar_names = lidar_topics or rig.lidar.topics
    by_name = {s.name: s for s in streams}

    for name in (*radar_names, *lidar_names):
        if name not in by_name:
            raise SourceError(
                f"{where}: stream {name!r} not found; streams here: {_describe(streams)}"
            )

    ports = rig.radar.udp_ports
    radar = _candidates(
        streams, radar_names, RADAR_KINDS, lambda s: not ports or _udp_port(s) in (None, *ports)
    )
    if not radar:
        raise _none_found(streams, where, "radar", "SMS datagrams or radar cube messages")
    kinds = {s.kind for s in radar}
    if len(kinds) > 1:
        raise SourceError(
            f"{where}: radar streams of different kinds ({_describe(radar)}); "
            "choose one with --radar-topic"
        )
    if radar[0].kind == StreamKind.RADAR_CUBE and len(radar) > 1:
        raise SourceError(
            f"{where}: several radar cube streams ({_describe(radar)}); choose one with --radar-topic"
        )

    lidar = _candidates(streams, lidar_names, LIDAR_KINDS, lambda s: True)
    if not lidar:
        raise _none_found(streams, where, "LiDAR", "PointCloud2 or VelodyneScan")
    if len(lidar) > 1:
        raise SourceError(
            f"{where}: several LiDAR streams ({_describe(lidar)}); choose one with --lidar-topic"
        )
    return StreamSelection(radar=tuple(radar), lidar=lidar[0])


def _candidates(
    streams: list[StreamInfo],
    names: tuple[str, ...],
    kinds: tuple[StreamKind, ...],
    keep: Callable[[StreamInfo], bool],
) -> list[StreamInfo]:
    """The streams ``names`` when given (they exist), else those of ``kinds`` with
    messages that ``keep`` accepts."""
    if names:
        by_name = {s.name: s for s in streams}
        return [by_name[n] for n in names]
    return [s for s in streams if s.kind in kinds and s.count > 0 and keep(s)]


def _none_found(streams: list[StreamInfo], where: str, sensor: str, carried_by: str) -> SourceError:
    flag = "--radar-topic" if sensor == "radar" else "--lidar-topic"
    return SourceError(
        f"{where}: no {sensor} stream found ({carried_by}); "
        f"streams here: {_describe(streams)}; name one with {flag}"
    )
