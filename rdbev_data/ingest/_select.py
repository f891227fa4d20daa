"""Which streams of a recording carry the radar and the LiDAR."""

from __future__ import annotations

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

    if radar_names:
        radar = [by_name[n] for n in radar_names]
    else:
        radar = [s for s in streams if s.kind in RADAR_KINDS and s.count > 0]
        if rig.radar.udp_ports:
            radar = [
                s for s in radar if _udp_port(s) is None or _udp_port(s) in rig.radar.udp_ports
            ]
    if not radar:
        raise SourceError(
            f"{where}: no radar stream found (SMS datagrams or radar cube messages); "
            f"streams here: {_describe(streams)}; name one with --radar-topic"
        )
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

    if lidar_names:
        lidar = [by_name[n] for n in lidar_names]
    else:
        lidar = [s for s in streams if s.kind in LIDAR_KINDS and s.count > 0]
    if not lidar:
        raise SourceError(
            f"{where}: no LiDAR stream found (PointCloud2 or VelodyneScan); "
            f"streams here: {_describe(streams)}; name one with --lidar-topic"
        )
    if len(lidar) > 1:
        raise SourceError(
            f"{where}: several LiDAR streams ({_describe(lidar)}); choose one with --lidar-topic"
        )
    return StreamSelection(radar=tuple(radar), lidar=lidar[0])
