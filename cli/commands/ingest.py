"""``rdbev ingest``."""

from __future__ import annotations

from typing import Any

import click

from rdbev_data.config import SplitConfig, SyncConfig, load_rig, with_radar
from rdbev_data.ingest import IngestOptions, IngestReport, ingest

from .._common import (
    Command,
    choice_option,
    echo_report,
    executor_options,
    json_option,
    output_option,
    progress_bar,
    reports_errors,
)


def _print_report(report: IngestReport) -> None:
    click.echo(
        f"wrote {report.frames} frames in {len(report.sequences)} sequences to {report.output}"
    )
    for seq in report.sequences:
        note = " (already complete, kept)" if seq.skipped_existing else ""
        click.echo(f"  {seq.id:<32} {seq.split:<5} {seq.frames:>6} frames{note}")
    for rec in report.recordings:
        st = rec.offset_stats
        radar = rec.radar or {}
        dropped = {k: v for k, v in radar.get("totals", {}).get("frames_dropped", {}).items() if v}
        click.echo(
            f"  {rec.path}: {rec.radar_frames} radar / {rec.lidar_frames} LiDAR frames, "
            f"{rec.pairs} pairs, unpaired radar {rec.unpaired_radar} / LiDAR {rec.unpaired_lidar}, "
            f"offset mean {st.get('mean_abs_offset_ms', 0):.2f} ms p95 {st.get('p95_abs_offset_ms', 0):.2f} ms "
            f"max {st.get('max_abs_offset_ms', 0):.2f} ms"
        )
        if dropped:
            click.echo(f"    radar frames dropped by reason: {dropped}")
        for sensor, gaps in rec.gaps.items():
            if gaps:
                total = sum(g["missing_frames"] for g in gaps)
                click.echo(f"    {sensor} gaps: {len(gaps)} ({total} frames missing)")
        for src in rec.log.get("sources", []):
            if src.get("truncated_at") is not None:
                click.echo(
                    f"    log cut short: reading {src['path']} stopped at byte "
                    f"{src['truncated_at']} of {src['size_bytes']}"
                )
        dec = rec.decode
        if dec.get("lidar_decode_errors") or dec.get("lidar_nonfinite_points"):
            click.echo(
                f"    LiDAR: {dec['lidar_decode_errors']} undecodable messages, "
                f"{dec['lidar_nonfinite_points']} non-finite points dropped"
            )
    for seq_id in report.replaced:
        click.echo(f"  replaced sequence: {seq_id}")
    for item in report.skipped_inputs:
        click.echo(f"  skipped input: {item}")
    click.echo(f"  splits (frames): {report.splits}")


@click.command("ingest", cls=Command)
@click.argument("raw", nargs=-1, required=True, type=click.Path(exists=True))
@output_option("Dataset folder (NAME.zarr).")
@click.option(
    "--rig", type=click.Path(dir_okay=False), help="Rig TOML (default: the paper's reference rig)."
)
@click.option("--radar-topic", multiple=True, help="Radar stream (topic or udp:PORT); repeatable.")
@click.option("--lidar-topic", help="LiDAR stream (topic).")
@click.option(
    "--max-offset-ms", type=float, help="Pairing tolerance (default: half a radar period)."
)
@choice_option("--anchor", choices=("lidar", "radar"), default="lidar")
@click.option(
    "--radar-time-offset-ms",
    type=float,
    help="How much later the radar's stamps are than the LiDAR's (subtracted before "
    "pairing; default: the rig's radar.time_offset_ms, 0 without one). "
    "`rdbev calibrate` estimates it.",
)
@choice_option(
    "--time-source",
    choices=("receive", "header"),
    default="receive",
    help="Frame time: receive/log time or the messages' header stamps.",
)
@click.option(
    "--gap-s",
    type=float,
    default=1.0,
    show_default=True,
    help="Cut sequences at time gaps over this.",
)
@click.option("--val-fraction", type=float, default=0.3, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the sequence split.")
@click.option(
    "--split-file",
    type=click.Path(exists=True, dir_okay=False),
    help="Explicit sequence -> split file.",
)
@click.option(
    "--keep-incomplete", is_flag=True, help="Keep incomplete radar frames (filled, flagged)."
)
@click.option("--overwrite", is_flag=True, help="Replace an existing dataset.")
@click.option(
    "--append", is_flag=True, help="Add the logs as new sequences to an existing dataset."
)
@click.option(
    "--replace", is_flag=True, help="With --append: re-ingest logs already in the dataset."
)
@executor_options("recording")
@json_option("the report")
@reports_errors
def command(
    raw: tuple[str, ...],
    output: str,
    rig: str | None,
    radar_topic: tuple[str, ...],
    lidar_topic: str | None,
    max_offset_ms: float | None,
    anchor: str,
    radar_time_offset_ms: float | None,
    time_source: str,
    gap_s: float,
    val_fraction: float,
    seed: int,
    split_file: str | None,
    keep_incomplete: bool,
    overwrite: bool,
    append: bool,
    replace: bool,
    workers: int,
    scheduler: str | None,
    json_path: str | None,
) -> None:
    """Decode raw logs, pair radar and LiDAR frames, split sequences, write the dataset.

    Each RAW is one recording: a log file, or a folder of files recorded together.

    Example: rdbev ingest sim/seq_0000.mcap sim/seq_0001.mcap --rig sim/rig.toml -o drive.zarr
    """
    rig_config = load_rig(rig)
    if radar_time_offset_ms is not None:
        rig_config = with_radar(rig_config, time_offset_ms=radar_time_offset_ms)
    options = IngestOptions(
        rig=rig_config,
        sync=SyncConfig(max_offset_ms=max_offset_ms, anchor=anchor, time_source=time_source),
        split=SplitConfig(val_fraction=val_fraction, seed=seed, gap_s=gap_s, split_file=split_file),
        radar_topics=radar_topic,
        lidar_topics=(lidar_topic,) if lidar_topic else (),
        keep_incomplete=keep_incomplete,
        overwrite=overwrite,
        append=append,
        replace=replace,
        workers=workers,
        scheduler=scheduler,
    )
    with progress_bar() as bar:
        task = bar.add_task("ingesting recordings", total=len(raw))

        def progress(event: str, info: dict[str, Any]) -> None:
            if event == "recording":
                bar.advance(task)

        report = ingest(raw, output, options, progress)
    echo_report(json_path, report.to_dict(), lambda: _print_report(report))
