"""``rdbev calibrate``: check the rig's radar mount and time offset against the data."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from rdbev_data.calibrate import (
    INSUFFICIENT,
    QUANTITIES,
    CalibrationReport,
    SequenceCalibration,
    calibrate,
    calibrated_rig,
    write_rig,
)
from rdbev_data.store import open_dataset, parse_storage_options

from .._common import (
    executor_options,
    json_option,
    reports_errors,
    res_option,
    sequence_stage,
    split_option,
    storage_options_option,
)


def _value(value: float | None, unit: str) -> str:
    if value is None:
        return "-"
    return f"{value:.1f}" if unit == "ms" else f"{value:.3f}"


def _rows(result: SequenceCalibration) -> list[str]:
    lines = []
    for key, (_, unit) in QUANTITIES.items():
        q = result.quantities[key]
        sigma = "" if q.uncertainty is None else f"+-{_value(q.uncertainty, unit)}"
        note = f" ({q.reason})" if q.reason else ""
        lines.append(
            f"  {key:<15} {_value(q.rig, unit):>9} {_value(q.estimate, unit):>10} "
            f"{sigma:>9}  {q.verdict}{note}"
        )
    return lines


def _mirrored(value: bool | None) -> str:
    return {True: "yes (rx order reversed)", False: "no", None: "not known"}[value]


def _text(report: CalibrationReport, rig_path: str | None) -> str:
    pooled = report.pooled
    lines = [
        f"calibration of {report.location} ({report.res} m labels, split {report.split}): "
        f"{report.frames} frames in {len(report.sequences)} sequences, {report.seconds:.1f} s",
        f"  {'quantity':<15} {'rig':>9} {'estimate':>10} {'':>9}  verdict",
        *_rows(pooled),
        f"  azimuth mirrored: {_mirrored(pooled.azimuth_mirrored)}",
    ]
    agreement = pooled.agreement_db
    if agreement["rig"] is not None and agreement["estimate"] is not None:
        lines.append(
            f"  radar power on LiDAR-occupied cells: {agreement['rig']:.2f} dB above its "
            f"range gate's median at the rig's pose, {agreement['estimate']:.2f} dB at the estimate"
        )
    lines.append("per sequence (rig, estimate, verdict):")
    for seq in report.sequences:
        cells = []
        for key, (_, unit) in QUANTITIES.items():
            q = seq.quantities[key]
            verdict = "?" if q.verdict == INSUFFICIENT else q.verdict
            cells.append(f"{key} {_value(q.estimate, unit)} {verdict}")
        lines.append(f"  {seq.id:<24} {seq.frames:>5} frames  " + ", ".join(cells))
    lines.append(_advice(report, rig_path))
    return "\n".join(lines)


def _advice(report: CalibrationReport, rig_path: str | None) -> str:
    verdict = report.verdict
    if verdict == "ok":
        return "the rig agrees with the data: nothing to do"
    if verdict == "recalibrate":
        target = rig_path or "fixed.toml"
        written = "written to" if rig_path else "write it with --write-rig"
        return (
            f"recalibrate: the corrected rig is {written} {target}; re-ingest the logs "
            f"with `rdbev ingest ... --rig {target}` and rebuild the labels"
        )
    missing = [k for k, q in report.pooled.quantities.items() if q.verdict == INSUFFICIENT]
    return (
        f"insufficient data for {', '.join(missing)}: calibrate on more or longer drives "
        "with starts, stops and structure on both sides"
    )


def _check_rig_path(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """Refuse, before any work, a --write-rig FILE whose folder does not exist."""
    if value is not None and not Path(value).parent.is_dir():
        raise click.BadParameter(
            f"{value}: folder {Path(value).parent} does not exist; create it first"
        )
    return value


@click.command("calibrate")
@click.argument("dataset")
@res_option(help="Resolution of the labels to use (m).")
@split_option("Sequences to calibrate on.", default="all")
@json_option("the report")
@click.option(
    "--write-rig",
    "rig_path",
    type=click.Path(dir_okay=False),
    callback=_check_rig_path,
    help="Write the rig with the estimates applied to this TOML file (for `rdbev ingest --rig`).",
)
@executor_options("sequence")
@storage_options_option
@reports_errors
@sequence_stage("calibrate")
def command(
    dataset: str,
    res: float,
    split: str,
    json_path: str | None,
    rig_path: str | None,
    workers: int,
    scheduler: str | None,
    storage_options: tuple[str, ...],
    progress: Callable[[str, int, int], None],
) -> tuple[dict[str, Any], Callable[[], None]]:
    """Estimate the radar's yaw, x and y in the LiDAR frame and its time offset from
    DATASET (labels at --res needed), per sequence and over all, and say whether the
    rig needs recalibrating.

    The time offset needs the ego speed to change (starts, stops, braking); the mount
    needs labelled structure at several azimuths and ranges.  What the data cannot
    support is reported as "insufficient data".

    \b
    Examples:
      rdbev calibrate drive.zarr
      rdbev calibrate drive.zarr --json report.json --write-rig fixed.toml
      rdbev ingest logs/* --rig fixed.toml -o fixed.zarr && rdbev labels fixed.zarr --res 0.5
    """
    options = parse_storage_options(storage_options) or None
    report = calibrate(
        dataset,
        res,
        split=split,
        workers=workers,
        scheduler=scheduler,
        storage_options=options,
        progress=progress,
    )
    if rig_path:
        rig = open_dataset(dataset, options).rig
        write_rig(rig_path, calibrated_rig(rig, report))
    return report.to_dict(), lambda: click.echo(_text(report, rig_path))
