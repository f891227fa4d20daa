"""``rdbev inspect``: what is in raw logs, without writing anything."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..records import DatagramBatch, StreamInfo, StreamKind

DECODERS: dict[StreamKind, str] = {
    StreamKind.RADAR_DATAGRAMS: "radar.CubeAssembler (SMS cube stream)",
    StreamKind.RADAR_CUBE: "radar.decode_radar_cube_msg",
    StreamKind.LIDAR_POINTS: "lidar.decode_pointcloud2",
    StreamKind.LIDAR_PACKETS: "lidar.decode_velodyne_scan",
    StreamKind.OTHER: "none",
}


NO_CUBE_DECODER = "none: SMS datagrams without a radar cube"  # the prefix, then what they are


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


def _sms_report(reader: Any, streams: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per UDP port SMS statistics, counted without copying or decoding any cube.

    A datagram stream none of whose UDP ports carries a cube stream gets the decoder
    :data:`NO_CUBE_DECODER` and what its ports carry (``"carries"``), not the cube
    assembler that would find nothing in it."""
    from ..radar import scan_headers

    names = [s["name"] for s in streams if s["kind"] == str(StreamKind.RADAR_DATAGRAMS)]
    if not names:
        return []
    ports_of: dict[str, set[int]] = {name: set() for name in names}

    def batches() -> Iterator[DatagramBatch]:
        for batch in reader.datagram_batches(names):
            ports_of[batch.stream].update(np.unique(batch.udp_port).tolist())
            yield batch

    entries = sms_ports(scan_headers(batches()).to_dict())
    by_port = {e["udp_port"]: e for e in entries}
    for stream in streams:
        mine = [by_port[p] for p in sorted(ports_of.get(stream["name"], ())) if p in by_port]
        if mine and not any(e["holds_cube"] for e in mine):
            what = sorted(
                {n for e in mine for n in (e["port_names"] or e["app_protocol_names"]).values()}
            )
            stream["decoder"] = NO_CUBE_DECODER + (f" ({', '.join(what)})" if what else "")
            stream["carries"] = "; ".join(e["carries"] for e in mine)
    return entries


def _counted(counts: dict[str, int], names: dict[str, str], what: str) -> str:
    return ", ".join(
        f"{names.get(k, 'unknown')} ({what} {k}) x {n}"
        for k, n in sorted(counts.items(), key=lambda kv: int(kv[0]))
    )


def carries(entry: dict[str, Any]) -> str:
    """What a UDP port's SMS datagrams carry, in words: application protocols and port
    ids by name (as far as public documents name them), and whether any is a cube."""
    parts = []
    if entry["app_protocols"]:
        parts.append(_counted(entry["app_protocols"], entry["app_protocol_names"], "app protocol"))
    if entry["port_ids"]:
        parts.append(_counted(entry["port_ids"], entry["port_names"], "port id"))
    if not entry["holds_cube"]:
        parts.append("no radar cube")
    return "; ".join(parts) or "no valid SMS datagram"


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
            "app_protocol_names": dict(info.get("app_protocol_names", {})),
            "port_ids": {str(k): v for k, v in info.get("port_ids", {}).items()},
            "port_names": dict(info.get("port_names", {})),
            "holds_cube": bool(info.get("holds_cube", False)),
            "frames_complete": int(info.get("frames_complete", 0)),
            "frames_incomplete": int(info.get("frames_incomplete", 0)),
        }
        entry["carries"] = carries(entry)
        out.append(entry)
    return out


def inspect_logs(paths: Sequence[str | Path]) -> dict[str, Any]:
    """``{"sources": [{"path", "format", "size_bytes", "streams": [...], "sms": [...]}]}``.

    A stream's ``decoder`` names the function that decodes it; a datagram stream that
    holds no cube says so (:data:`NO_CUBE_DECODER`) and what it ``carries`` instead.
    Each ``sms`` entry (one per UDP port) counts datagrams, bad ones by reason,
    application protocols and port ids (with their names), cube frames, and says in
    ``carries`` what the port's datagrams hold."""
    from ..sources import open_recording

    sources = []
    for raw in paths:
        recording = open_recording([raw])
        for reader in recording.sources:
            stream_dicts = [_stream_dict(s) for s in reader.streams()]
            entry: dict[str, Any] = {
                "path": str(reader.path),
                "format": reader.format,
                "size_bytes": getattr(reader, "size_bytes", None),
                "streams": stream_dicts,
                "sms": _sms_report(reader, stream_dicts),
            }
            skipped = getattr(reader, "skipped", None)
            if skipped:
                entry["skipped"] = dict(skipped)
            truncated = getattr(reader, "truncated_at", None)
            if truncated is not None:
                entry["truncated_at"] = truncated
            sources.append(entry)
    return {"sources": sources}
