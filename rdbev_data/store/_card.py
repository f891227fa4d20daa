"""Summaries of a dataset: the ``rdbev info`` record, its text form, and the
Markdown dataset card (``rdbev info --markdown``)."""

from __future__ import annotations

import json
from pathlib import PurePosixPath
from typing import Any

import numpy as np

from ..split import SPLITS
from ._reader import Dataset

__all__ = ["dataset_card", "dataset_summary", "summary_text"]


def dataset_summary(ds: Dataset) -> dict[str, Any]:
    """What ``rdbev info --json`` prints: format, counts per split, sequences, labels."""
    record = ds.record
    coverage = ds.label_coverage()
    n_seq = len(ds.sequences())
    splits = dict.fromkeys(SPLITS, 0) | ds.splits()
    sequences = []
    points = 0
    duration_s = 0.0
    for info in ds.sequences():
        reader = ds.sequence(info.id)
        attrs = reader.attrs
        seq_duration = (
            int(attrs.get("end_time_ns", 0)) - int(attrs.get("start_time_ns", 0))
        ) * 1e-9
        duration_s += seq_duration
        points += int(attrs.get("n_points", 0))
        sequences.append(
            {
                "id": info.id,
                "split": info.split,
                "frames": info.n_frames,
                "source": info.source,
                "duration_s": round(seq_duration, 3),
                "labels": reader.label_resolutions(),
            }
        )
    radar, lidar = record["rig"]["radar"], record["rig"]["lidar"]
    return {
        "location": ds.location,
        "format": record["format"],
        "format_version": ds.format_version,
        "dataset_id": ds.dataset_id,
        "toolkit_version": record["toolkit_version"],
        "created": record["created"],
        "frames": ds.n_frames,
        "points": points,
        "duration_s": round(duration_s, 3),
        "splits": splits,
        "split_sequences": {
            name: len(ds.sequences(name)) for name in sorted(set(splits) | set(ds.splits()))
        },
        "labels": ds.label_resolutions(),
        "labels_partial": {key: count for key, count in coverage.items() if count < n_seq},
        "rig": {
            "name": record["rig"]["name"],
            "radar": radar["model"],
            "cube_shape": [
                len(radar["chirp_labels"]),
                radar["n_rx"],
                radar["n_range"],
                radar["n_doppler"],
                2,
            ],
            "lidar": lidar["model"],
        },
        "sources": len(record["sources"]),
        "sequences": sequences,
    }


def summary_text(summary: dict[str, Any]) -> str:
    """The human form of :func:`dataset_summary`."""
    rig = summary["rig"]
    lines = [
        f"{summary['location']}",
        f"  format      {summary['format']} {summary['format_version']} (rdbev {summary['toolkit_version']})",
        f"  dataset id  {summary['dataset_id']}, created {summary['created']}",
        f"  rig         {rig['name']}: {rig['radar']} cube {tuple(rig['cube_shape'])}, {rig['lidar']}",
        f"  frames      {summary['frames']} in {len(summary['sequences'])} sequences, "
        f"{summary['duration_s']:.1f} s, from {summary['sources']} source logs",
    ]
    for name, frames in summary["splits"].items():
        lines.append(
            f"  {name:<11} {frames} frames, {summary['split_sequences'].get(name, 0)} sequences"
        )
    labels = ", ".join(summary["labels"]) or "none (run `rdbev labels`)"
    lines.append(f"  labels      {labels}")
    for key, count in summary["labels_partial"].items():
        lines.append(
            f"  partial     labels {key} in {count} of {len(summary['sequences'])} sequences"
        )
    return "\n".join(lines)


def dataset_card(ds: Dataset) -> str:
    """A Markdown dataset card: what the dataset is, how it was made, rig, splits,
    labels, statistics, format, and how to load it with plain zarr + pyarrow."""
    summary = dataset_summary(ds)
    record = ds.record
    name = PurePosixPath(ds.location.rstrip("/")).name
    first = summary["sequences"][0]["id"] if summary["sequences"] else "SEQUENCE"
    rig = record["rig"]
    radar = rig["radar"]
    out = [
        f"# {name}",
        "",
        "Radar machine-learning dataset in the rdbev format: per-frame pre-beamforming "
        "range-Doppler cubes of every receive antenna (complex int16) paired with LiDAR "
        "scans, and, where built, visibility-aware BEV occupancy labels "
        "(0 outside the radar's field of view, 1 unknown, 2 free, 3 occupied).",
        "",
        "## How it was made",
        "",
        f"Written by rdbev {record['toolkit_version']} on {record['created']} "
        f"(dataset id `{record['dataset_id']}`) from {len(record['sources'])} log(s):",
        "",
        "| log | format | bytes | SHA-256 |",
        "|---|---|---|---|",
        *(
            f"| `{s['path']}` | {s['format']} | {s['size_bytes']} | `{s['sha256']}` |"
            for s in record["sources"]
        ),
        "",
        f"Pairing: {_kv(record['sync'])}.  Splits by sequence: {_kv(record['split'])}.",
        "",
        "## Rig",
        "",
        f"- radar: {radar['model']}, {radar['n_rx']} rx, chirps {', '.join(radar['chirp_labels'])}, "
        f"{radar['n_range']} range gates of {radar['range_gate_m']} m, {radar['n_doppler']} Doppler bins of "
        f"{radar['doppler_bin_mps']} m/s, HFOV {radar['hfov_deg']} deg, {radar['frame_rate_hz']} Hz, at "
        f"x {radar['x_m']} m, y {radar['y_m']} m, z {radar['z_m']} m, yaw {radar['yaw_deg']} deg in the LiDAR frame",
        f"- LiDAR: {rig['lidar']['model']}, {rig['lidar']['frame_rate_hz']} Hz (its frame is the reference: "
        "x forward, y left, z up)",
        "",
        "## Splits",
        "",
        "| split | sequences | frames |",
        "|---|---|---|",
        *(
            f"| {k} | {summary['split_sequences'].get(k, 0)} | {v} |"
            for k, v in summary["splits"].items()
        ),
        "",
        "## Labels",
        "",
        *_label_lines(ds, summary),
        "",
        "## Statistics",
        "",
        *_stat_lines(ds, summary),
        "",
        "## Format",
        "",
        f"{record['format']} {record['format_version']}: a Zarr v3 group with `index.parquet` (one row per "
        "frame) and `sequences/<id>/` holding `radar/cube` int16 (n, chirp, rx, range, doppler, 2), "
        "`radar/time_ns`, `radar/sensor_time`, `radar/frame_counter`, `lidar/time_ns`, `lidar/points` "
        "float32 (P, 4), `lidar/offsets` (n + 1) and `labels/<res>/state` uint8 (n, H, W).  Every chunk "
        "carries a crc32c checksum; `rdbev validate` checks everything.",
        "",
        "## Loading without rdbev",
        "",
        "From the folder that holds the dataset:",
        "",
        "```python",
        "import zarr, pyarrow.parquet as pq",
        f'index = pq.read_table("{name}/index.parquet")  # one row per frame',
        f'seq = zarr.open_group("{name}", mode="r")["sequences/{first}"]',
        'cube = seq["radar/cube"][0]  # int16 (chirp, rx, range, doppler, 2): last axis real, imag',
        'a, b = seq["lidar/offsets"][0:2]; points = seq["lidar/points"][a:b]  # float32 (N, 4) x, y, z, intensity',
        "```",
    ]
    return "\n".join(out)


def _kv(config: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {json.dumps(v)}" for k, v in config.items())


def _label_lines(ds: Dataset, summary: dict[str, Any]) -> list[str]:
    if not summary["labels"] and not summary["labels_partial"]:
        return ["No labels yet; build them with `rdbev labels DATASET --res 0.5`."]
    lines = []
    for key in sorted(set(summary["labels"]) | set(summary["labels_partial"]), key=float):
        holder = next(s["id"] for s in summary["sequences"] if key in s["labels"])
        attrs = ds.sequence(holder).label_attrs(key)
        grid = attrs.get("grid", {})
        coverage = (
            "all sequences"
            if key in summary["labels"]
            else f"{summary['labels_partial'][key]} sequences"
        )
        lines.append(
            f"- `{key}` m: grid {grid.get('height')} x {grid.get('width')} over x "
            f"[{grid.get('x_min_m')}, {grid.get('x_max_m')}) m, y [{grid.get('y_min_m')}, {grid.get('y_max_m')}) m, "
            f"{coverage}; config: `{json.dumps(attrs.get('label_config', {}), sort_keys=True)}`"
        )
    return lines


def _stat_lines(ds: Dataset, summary: dict[str, Any]) -> list[str]:
    frames = max(summary["frames"], 1)
    lines = [
        f"- {summary['frames']} frames in {len(summary['sequences'])} sequences, {summary['duration_s']:.1f} s",
        f"- {summary['points'] / frames:.0f} LiDAR points per frame on average",
    ]
    offsets = ds.index().column("offset_ns").to_numpy()
    if offsets.size:
        abs_ms = np.abs(offsets) * 1e-6
        lines.append(
            f"- radar-LiDAR time offset: median {np.median(abs_ms):.2f} ms, max {abs_ms.max():.2f} ms"
        )
    return lines
