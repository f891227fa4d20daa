"""``rdbev inspect``: what is in raw logs, without writing anything."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..records import StreamInfo, StreamKind

DECODERS: dict[StreamKind, str] = {
    StreamKind.RADAR_DATAGRAMS: "radar.CubeAssembler (SMS cube stream)",
    StreamKind.RADAR_CUBE: "radar.decode_radar_cube_msg",
    StreamKind.LIDAR_POINTS: "lidar.decode_pointcloud2",
    StreamKind.LIDAR_PACKETS: "lidar.decode_velodyne_scan",
    StreamKind.OTHER: "none",
}


def _stream_dict(stream: StreamInfo) -> dict[str, Any]:
    return {
        "name": stream.name,
        "kind": str(stream.kind),
        "type": stream.msgtype,
        "count": stream.count,
        "rate_hz": round(stream.rate_hz, 3),
        "start_ns": stream.start_ns,
        "end_ns": stream.end_ns,
        "decoder": DECODERS[stream.kind],
    }


def _sms_report(reader: Any, streams: list[StreamInfo]) -> list[dict[str, Any]]:
    """Per UDP port SMS statistics, counted without copying or decoding any cube."""
    from ..radar import scan_headers

    names = [s.name for s in streams if s.kind == StreamKind.RADAR_DATAGRAMS]
    if not names:
        return []
    return sms_ports(scan_headers(reader.datagram_batches(names)).to_dict())


def sms_ports(stats: dict[str, Any]) -> list[dict[str, Any]]:
    """The ``sms`` entries of inspect's JSON from an assembler's statistics."""
    ports = stats.get("ports", stats)
    out = []
    for port, info in sorted(ports.items(), key=lambda kv: int(kv[0])):
        bad = info.get("bad_datagrams", 0)
        bad_total = bad if isinstance(bad, int) else sum(bad.values())
        entry = {
            "udp_port": int(port),
            "datagrams": int(info.get("datagrams", 0)),
            "bad_datagrams": bad_total,
            "bad_by_reason": info.get("bad_by_reason", bad if isinstance(bad, dict) else {}),
            "crc_errors": int(info.get("crc_errors", 0)),
            "app_protocols": {str(k): v for k, v in info.get("app_protocols", {}).items()},
            "port_ids": {str(k): v for k, v in info.get("port_ids", {}).items()},
            "frames_complete": int(info.get("frames_complete", 0)),
            "frames_incomplete": int(info.get("frames_incomplete", 0)),
        }
        out.append(entry)
    return out


def inspect_logs(paths: Sequence[str | Path]) -> dict[str, Any]:
    """``{"sources": [{"path", "format", "size_bytes", "streams": [...], "sms": [...]}]}``."""
    from ..sources import open_recording

    sources = []
    for raw in paths:
        recording = open_recording([raw])
        for reader in recording.sources:
            streams = reader.streams()
            entry: dict[str, Any] = {
                "path": str(reader.path),
                "format": reader.format,
                "size_bytes": getattr(reader, "size_bytes", None),
                "streams": [_stream_dict(s) for s in streams],
                "sms": _sms_report(reader, streams),
            }
            skipped = getattr(reader, "skipped", None)
            if skipped:
                entry["skipped"] = dict(skipped)
            truncated = getattr(reader, "truncated_at", None)
            if truncated is not None:
                entry["truncated_at"] = truncated
            sources.append(entry)
    return {"sources": sources}
