"""``rdbev simulate``."""

from __future__ import annotations

import time
from typing import Any

import click

from rdbev_data.config import load_rig
from rdbev_data.sim import (
    EGO_MOTIONS,
    FORMATS,
    LidarSimOptions,
    MountError,
    SceneOptions,
    SimOptions,
    SimReport,
    parse_fault_spec,
    parse_mount_error,
    simulate,
)

from .._common import (
    Command,
    choice_option,
    echo_report,
    json_option,
    progress_bar,
    reports_errors,
    workers_option,
)


def _print_report(report: SimReport, elapsed_s: float) -> None:
    totals = report.totals()
    click.echo(
        f"simulated {len(report.sequences)} sequence{'s' * (len(report.sequences) != 1)} "
        f"x {report.seconds:g} s "
        f"({totals['radar_frames']} radar frames, {totals['lidar_scans']} LiDAR scans, "
        f"{totals['datagrams']} datagrams) as {report.format} into {report.out_dir} "
        f"in {elapsed_s:.1f} s"
    )
    for seq in report.sequences:
        lo, hi = seq.ego_speed_range_mps
        speed = f"{lo:.1f}" if hi - lo < 0.05 else f"{lo:.1f}-{hi:.1f}"
        click.echo(
            f"  {seq.seq_id}: {', '.join(seq.paths)}  ego {speed} m/s, "
            f"{sum(seq.objects.values())} objects, {seq.mean_scatterers:.0f} scatterers/frame, "
            f"max |count| {seq.max_abs_count}, clipped {seq.clipped_values}"
        )
        if seq.faults:
            injected = ", ".join(f"{k} {v}" for k, v in seq.faults.items() if v)
            click.echo(f"    faults injected: {injected or 'none'}")
    errors = report.rig_errors
    changes = [f"{k} {v:g}" for k, v in errors["mount_error"].items() if v]
    if errors["clock_offset_ms"]:
        changes.append(f"clock offset {errors['clock_offset_ms']:g} ms")
    if errors["mirror_rx"]:
        changes.append("rx order mirrored")
    if changes:
        click.echo(
            f"  rig errors injected (the logs hold the true radar, {report.rig_path} the "
            f"nominal one): {', '.join(changes)}"
        )
    click.echo(f"  rig: {report.rig_path}; truth: truth/; report: simulation.json")
    click.echo(
        f"next: rdbev ingest {report.out_dir}/* --rig {report.out_dir}/rig.toml -o DATASET.zarr"
    )


@click.command("simulate", cls=Command)
@click.argument("out", type=click.Path(file_okay=False))
@click.option("--sequences", type=int, default=3, show_default=True, help="Number of drives.")
@click.option(
    "--seconds", type=float, default=10.0, show_default=True, help="Length of each drive."
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of scenes and noise.")
@choice_option(
    "--format",
    "fmt",
    choices=FORMATS,
    default="mcap",
    help="Log format (pcap: a folder per drive with radar.pcap and lidar.mcap).",
)
@click.option(
    "--faults",
    help="Damage radar datagrams: KEY=RATE,... with keys drop, dup, reorder, corrupt, "
    "truncate (per datagram) and distance (largest reorder distance).",
)
@click.option(
    "--rig", type=click.Path(dir_okay=False, exists=True), help="Rig TOML (default: reference rig)."
)
@click.option(
    "--lidar-decimation",
    type=int,
    default=1,
    show_default=True,
    help="Fire every N-th LiDAR azimuth step only (a lighter scan; 1 = the real scanner).",
)
@choice_option(
    "--ego-motion",
    choices=EGO_MOTIONS,
    default="urban",
    help="How the ego drives: urban (starts, cruises at 5-15 m/s, brakes, stops) or "
    "one constant speed of 2-7 m/s.",
)
@click.option(
    "--mount-error",
    help="Log a radar mounted otherwise than rig.toml says: yaw_deg=V,x_m=V,y_m=V "
    "(LiDAR frame; keys left out are 0).",
)
@click.option(
    "--clock-offset-ms",
    type=float,
    default=0.0,
    show_default=True,
    help="Stamp radar frames this much later than they were measured.",
)
@click.option(
    "--mirror-rx", is_flag=True, help="Send the rx channels in the reverse order of rig.toml's."
)
@workers_option("sequence", "; the same output as 1")
@click.option("--overwrite", is_flag=True, help="Replace logs already in OUT.")
@json_option("the report")
@reports_errors
def command(
    out: str,
    sequences: int,
    seconds: float,
    seed: int,
    fmt: str,
    faults: str | None,
    rig: str | None,
    lidar_decimation: int,
    ego_motion: str,
    mount_error: str | None,
    clock_offset_ms: float,
    mirror_rx: bool,
    workers: int,
    overwrite: bool,
    json_path: str | None,
) -> None:
    """Write simulated raw logs (radar cube stream + LiDAR), their rig.toml and truth.

    Example: rdbev simulate sim --sequences 3 --seconds 10 --faults drop=0.01,dup=0.005

    \b
    A rig that is not what rig.toml says (to try `rdbev calibrate` on):
      rdbev simulate wrong --mount-error yaw_deg=2,y_m=0.3 --clock-offset-ms 60
    """
    rig_config = load_rig(rig)
    spec = parse_fault_spec(faults) if faults else None
    options = SimOptions(
        scene=SceneOptions(ego_motion=ego_motion),
        lidar=LidarSimOptions(azimuth_decimation=lidar_decimation),
        mount_error=parse_mount_error(mount_error) if mount_error else MountError(),
        clock_offset_s=clock_offset_ms / 1e3,
        mirror_rx=mirror_rx,
    )
    start = time.perf_counter()
    with progress_bar() as bar:
        tasks: dict[str, Any] = {}

        def progress(event: str, info: dict[str, Any]) -> None:
            if event == "sequence":
                total = info["radar_frames"] + info["lidar_scans"]
                tasks[info["seq_id"]] = bar.add_task(f"simulating {info['seq_id']}", total=total)
            elif event in ("radar", "lidar"):
                bar.advance(tasks[info["seq_id"]])
            elif event == "sequence_done":
                task = tasks[info["report"].seq_id]
                bar.update(task, completed=bar.tasks[task].total or 0)

        report = simulate(
            out,
            sequences=sequences,
            seconds=seconds,
            seed=seed,
            fmt=fmt,
            faults=spec,
            rig=rig_config,
            options=options,
            overwrite=overwrite,
            workers=workers,
            progress=progress,
        )
    elapsed = time.perf_counter() - start
    echo_report(json_path, report.to_dict(), lambda: _print_report(report, elapsed))
