"""``rdbev labels``: build visibility-aware BEV labels of a dataset at one resolution."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import click

from rdbev_data.labels import LabelsReport, build_labels

from .._common import (
    Command,
    choice_option,
    executor_options,
    json_option,
    reports_errors,
    res_option,
    sequence_stage,
)


@click.command("labels", cls=Command)
@click.argument("dataset")
@res_option(required=True, help="Grid resolution in metres, e.g. 0.35.")
@choice_option(
    "--ground",
    choices=("height", "plane"),
    help="Ground removal: height threshold (the paper's) or a RANSAC plane. [default: the rig's]",
)
@click.option(
    "--ground-z", type=float, default=None, help="Height threshold in the LiDAR frame (m)."
)
@click.option("--bin-deg", type=float, default=None, help="Azimuth bin of the ray caster (deg).")
@click.option(
    "--occluded-occupied-observed",
    is_flag=True,
    default=None,
    help="Count occupied cells behind an occluder as observed.",
)
@executor_options("sequence")
@click.option("--overwrite", is_flag=True, help="Rebuild labels that exist at this resolution.")
@json_option("the report")
@reports_errors
@sequence_stage("labels")
def command(
    dataset: str,
    res: float,
    ground: str | None,
    ground_z: float | None,
    bin_deg: float | None,
    occluded_occupied_observed: bool | None,
    workers: int,
    scheduler: str | None,
    overwrite: bool,
    json_path: str | None,
    progress: Callable[[str, int, int], None],
) -> tuple[dict[str, Any], str]:
    """Build BEV label states of DATASET at --res metres.

    Per LiDAR frame: ground removal, 2D rays from the LiDAR over azimuth bins ending at
    the nearest obstacle (else the farthest ground return), and the radar HFOV from the
    rig; states 0 outside the HFOV, 1 unknown, 2 free, 3 occupied.  Options not given
    come from the rig's [labels] section.  Sequences already labelled with the same
    settings are skipped; other settings need --overwrite.

    \b
    Examples:
      rdbev labels drive.zarr --res 0.35
      rdbev labels drive.zarr --res 0.5 --ground plane --workers 4 --overwrite --json
      rdbev labels drive.zarr --res 0.35 --scheduler tcp://10.0.0.5:8786
    """
    overrides: dict[str, Any] = {
        key: value
        for key, value in (
            ("ground", ground),
            ("ground_z_m", ground_z),
            ("bin_deg", bin_deg),
            ("occluded_occupied_observed", occluded_occupied_observed),
        )
        if value is not None
    }
    report = build_labels(
        dataset,
        res,
        config_overrides=overrides,
        workers=workers,
        scheduler=scheduler,
        overwrite=overwrite,
        progress=progress,
    )
    return report.to_dict(), _text(report)


def _fraction(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _text(report: LabelsReport) -> str:
    data = report.to_dict()
    lines = [
        f"labels at {data['res']} m ({data['grid']['height']} x {data['grid']['width']}) in "
        f"{data['location']}: {data['sequences_labelled']} sequences labelled, "
        f"{data['sequences_skipped']} already done, {data['seconds']:.1f} s",
        f"{'sequence':24s} {'status':9s} {'frames':>7s} {'pos_frac':>9s} {'observed':>9s} {'unknown':>9s}",
    ]
    for seq in data["sequences"]:
        lines.append(
            f"{seq['id']:24s} {seq['status']:9s} {seq['frames']:7d} {_fraction(seq['pos_frac']):>9s} "
            f"{_fraction(seq['observable_frac']):>9s} {_fraction(seq['unknown_frac']):>9s}"
        )
    overall = data["overall"]
    lines.append(
        f"{'all':24s} {'':9s} {overall['frames']:7d} {_fraction(overall['pos_frac']):>9s} "
        f"{_fraction(overall['observable_frac']):>9s} {_fraction(overall['unknown_frac']):>9s}"
    )
    if overall["plane_fallbacks"]:
        lines.append(
            f"{overall['plane_fallbacks']} frames fell back from the plane fit to the height rule"
        )
    if overall["ignored_points"]:
        lines.append(
            f"{overall['ignored_points']} returns ignored (non-finite or at the LiDAR origin)"
        )
    return "\n".join(lines)
