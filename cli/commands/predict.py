"""``rdbev predict``: write a trained model's predictions store (needs the torch extra)."""

from __future__ import annotations

import click

from .._common import executor_options, reports_errors, storage_options_option


@click.command("predict")
@click.argument("run_dir")
@click.argument("dataset")
@click.option(
    "--split",
    type=click.Choice(["train", "val", "all"]),
    default="val",
    show_default=True,
    help="Frames to predict.",
)
@click.option(
    "-o",
    "--out",
    required=True,
    type=click.Path(),
    help="Predictions store to write (a .zarr folder).",
)
@click.option(
    "--device",
    type=click.Choice(["auto", "cpu", "cuda"]),
    default="auto",
    show_default=True,
    help="auto = CUDA when available.",
)
@click.option("--batch-size", type=click.IntRange(min=1), default=8, show_default=True)
@click.option(
    "--loader-workers",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="DataLoader worker processes (per task).",
)
@executor_options("sequence")
@click.option(
    "--amp",
    type=click.Choice(["none", "auto", "bf16", "fp16"]),
    default="none",
    show_default=True,
    help="Mixed precision (CUDA only).",
)
@click.option("--overwrite", is_flag=True, help="Replace an existing predictions store at OUT.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
@storage_options_option
@reports_errors
def command(
    run_dir: str,
    dataset: str,
    split: str,
    out: str,
    device: str,
    batch_size: int,
    loader_workers: int,
    workers: int,
    scheduler: str | None,
    amp: str,
    overwrite: bool,
    no_progress: bool,
    storage_options: tuple[str, ...],
) -> None:
    """Predict occupancy for DATASET's frames with the model of RUN_DIR.

    RUN_DIR is a folder written by `rdbev train` (or its checkpoint.pt).  Writes sigmoid
    probabilities (float16) to the predictions store OUT, for `rdbev eval`.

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
        out=out,
        device=device,
        batch_size=batch_size,
        loader_workers=loader_workers,
        workers=workers,
        scheduler=scheduler,
        amp=amp,
        overwrite=overwrite,
        progress=not no_progress,
        storage_options=options,
    )
    click.echo(f"wrote {path}")
