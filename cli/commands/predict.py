"""``rdbev predict``: write a trained model's predictions store (needs the torch extra)."""

from __future__ import annotations

import click

from rdbev_data.model import AMP_MODES

from .._common import (
    Command,
    choice_option,
    device_option,
    echo_report,
    executor_options,
    json_option,
    loader_workers_option,
    no_progress_option,
    output_option,
    predictions_summary,
    reports_errors,
    split_option,
    storage_options_option,
    text_wanted,
)


@click.command("predict", cls=Command, renamed={"--out": "--output"})
@click.argument("run_dir")
@click.argument("dataset")
@split_option("Frames to predict.")
@output_option("Predictions store to write (a .zarr folder).")
@device_option
@click.option("--batch-size", type=click.IntRange(min=1), default=8, show_default=True)
@loader_workers_option
@executor_options("sequence")
@choice_option("--amp", choices=AMP_MODES, default="none", help="Mixed precision (CUDA only).")
@click.option("--overwrite", is_flag=True, help="Replace an existing predictions store there.")
@no_progress_option
@json_option("a summary")
@storage_options_option
@reports_errors
def command(
    run_dir: str,
    dataset: str,
    split: str,
    output: str,
    device: str,
    batch_size: int,
    loader_workers: int,
    workers: int,
    scheduler: str | None,
    amp: str,
    overwrite: bool,
    no_progress: bool,
    json_path: str | None,
    storage_options: tuple[str, ...],
) -> None:
    """Predict occupancy for DATASET's frames with the model of RUN_DIR.

    RUN_DIR is a folder written by `rdbev train` (or its checkpoint.pt).  Writes sigmoid
    probabilities (float16) to the predictions store --output, for `rdbev eval`.

    \b
    Examples:
      rdbev predict runs/ab drive.zarr -o preds/ab.zarr
      rdbev predict runs/ab/checkpoint.pt drive.zarr --split all --device cpu -o preds/all.zarr
      rdbev predict runs/ab drive.zarr --device cpu --workers 4 -o preds/ab.zarr --overwrite
      rdbev eval drive.zarr preds/ab.zarr --res 0.5
    """
    from rdbev_data.model import predict
    from rdbev_data.store import parse_storage_options

    options = parse_storage_options(storage_options) or None
    path = predict(
        run_dir,
        dataset,
        None if split == "all" else split,
        out=output,
        device=device,
        batch_size=batch_size,
        loader_workers=loader_workers,
        workers=workers,
        scheduler=scheduler,
        amp=amp,
        overwrite=overwrite,
        progress=not no_progress and text_wanted(json_path),
        storage_options=options,
    )
    summary = predictions_summary(str(path), split=split)
    echo_report(
        json_path,
        summary,
        f"wrote {path}: {summary['sequences']} sequences, {summary['frames']} frames",
    )
