"""``rdbev baselines``: write a baseline's predictions (random prior, range energy,
beamform, cell prior)."""

from __future__ import annotations

import click

from rdbev_data.eval import BASELINES, run_baseline
from rdbev_data.store import parse_storage_options

from .._common import (
    Command,
    echo_report,
    executor_options,
    json_option,
    output_option,
    predictions_summary,
    reports_errors,
    res_option,
    split_option,
    storage_options_option,
)


@click.command("baselines", cls=Command)
@click.argument("dataset")
@res_option()
@click.option("--method", type=click.Choice(BASELINES), required=True, help="Baseline to run.")
@output_option("Predictions store to write.")
@split_option("Sequences to predict.")
@click.option(
    "--chirps",
    metavar="LABELS",
    help="beamform: chirp labels to sum, e.g. A, B, AB or A,C [default: all of the rig's].",
)
@click.option("--overwrite", is_flag=True, help="Replace an existing predictions store.")
@json_option("a summary")
@storage_options_option
@executor_options("sequence")
@reports_errors
def command(
    dataset: str,
    res: float,
    method: str,
    output: str,
    split: str,
    chirps: str | None,
    overwrite: bool,
    json_path: str | None,
    storage_options: tuple[str, ...],
    workers: int,
    scheduler: str | None,
) -> None:
    """Write a baseline's predictions for DATASET to a predictions store.

    random-prior predicts the train split's occupied fraction of M_sup everywhere;
    range-energy maps the per-frame normalised mean RD magnitude per range gate onto
    the cells at that distance from the radar; beamform is delay-and-sum over the rx
    antennas (the rig's rx_positions_m), its power summed over Doppler and the --chirps,
    looked up at each cell's range and azimuth from the radar; cell-prior predicts each
    cell's occupied frequency over the train split.  Formulas: docs/BASELINES.md.
    Evaluate the store with `rdbev eval`.

    \b
    Examples:
      rdbev baselines drive.zarr --res 0.5 --method random-prior -o prior.zarr
      rdbev baselines drive.zarr --method range-energy -o energy.zarr --split all --overwrite
      rdbev baselines drive.zarr --method range-energy -o energy.zarr --workers 4
      rdbev baselines drive.zarr --method beamform --chirps A -o beamform-a.zarr
      rdbev baselines drive.zarr --method cell-prior -o cell-prior.zarr
    """
    options = parse_storage_options(storage_options) or None
    path = run_baseline(
        dataset,
        res,
        method,
        output,
        split=split,
        overwrite=overwrite,
        storage_options=options,
        workers=workers,
        scheduler=scheduler,
        chirps=chirps,
    )
    summary = predictions_summary(str(path), method=method, split=split)
    echo_report(
        json_path,
        summary,
        f"wrote {path}: {method} at {summary['res']} m for split {split}, "
        f"{summary['sequences']} sequences, {summary['frames']} frames",
    )
