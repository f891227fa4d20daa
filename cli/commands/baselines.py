"""``rdbev baselines``: write the random-prior or range-energy baseline's predictions."""

from __future__ import annotations

import click

from rdbev_data.eval import BASELINES, open_predictions, run_baseline
from rdbev_data.store import parse_storage_options

from .._common import echo_json, executor_options, reports_errors, storage_options_option


@click.command("baselines")
@click.argument("dataset")
@click.option("--res", type=float, default=0.5, show_default=True, help="Label resolution (m).")
@click.option("--method", type=click.Choice(BASELINES), required=True, help="Baseline to run.")
@click.option(
    "-o", "--output", required=True, type=click.Path(), help="Predictions store to write."
)
@click.option(
    "--split",
    type=click.Choice(("val", "all", "train")),
    default="val",
    show_default=True,
    help="Sequences to predict.",
)
@click.option("--overwrite", is_flag=True, help="Replace an existing predictions store.")
@click.option("--json", "as_json", is_flag=True, help="Print a summary as JSON.")
@storage_options_option
@executor_options("sequence")
@reports_errors
def command(
    dataset: str,
    res: float,
    method: str,
    output: str,
    split: str,
    overwrite: bool,
    as_json: bool,
    storage_options: tuple[str, ...],
    workers: int,
    scheduler: str | None,
) -> None:
    """Write a baseline's predictions for DATASET to a predictions store.

    random-prior predicts the train split's occupied fraction of M_sup everywhere;
    range-energy maps the per-frame normalised mean RD magnitude per range gate onto
    the cells at that distance from the radar.  Evaluate the store with `rdbev eval`.

    \b
    Examples:
      rdbev baselines drive.zarr --res 0.5 --method random-prior -o prior.zarr
      rdbev baselines drive.zarr --method range-energy -o energy.zarr --split all --overwrite
      rdbev baselines drive.zarr --method range-energy -o energy.zarr --workers 4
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
    )
    preds = open_predictions(path)
    frames = sum(int(preds.probs(s).shape[0]) for s in preds.sequence_ids())
    summary = {
        "path": str(path),
        "method": method,
        "split": split,
        "res": preds.res,
        "sequences": len(preds.sequence_ids()),
        "frames": frames,
        "producer": preds.producer,
    }
    if as_json:
        echo_json(summary)
    else:
        click.echo(
            f"wrote {path}: {method} at {preds.res} m for split {split}, "
            f"{summary['sequences']} sequences, {frames} frames"
        )
