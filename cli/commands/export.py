"""``rdbev export``: copy a dataset (or a subset) as unsharded Zarr v2 for older readers."""

from __future__ import annotations

import click

from rdbev_data.export import export_dataset
from rdbev_data.store import parse_storage_options

from .._common import (
    Command,
    echo_report,
    json_option,
    output_option,
    reports_errors,
    split_option,
    storage_options_option,
)


@click.command(
    "export",
    cls=Command,
    epilog=(
        "Example: rdbev export out/demo.zarr -o out/demo-v2.zarr --split val --res 0.5  "
        "(then, in zarr-python 2: zarr.open_group('out/demo-v2.zarr', mode='r'))"
    ),
)
@click.argument("dataset")
@output_option(
    "Folder OUT to write (a new path, or an earlier export with --overwrite).", name="out"
)
@click.option(
    "--zarr-format",
    type=click.Choice(["2", "3"]),
    default="2",
    show_default=True,
    help="2: unsharded Zarr v2, Blosc-compressed chunks, no checksums (v2 has no crc32c codec). "
    "3: a subset copy in dataset format 1.0 (sharded, crc32c).",
)
@split_option("Copy only the sequences of this split.", default="all")
@click.option(
    "--sequences", metavar="ID,ID...", help="Copy only these sequences (comma separated)."
)
@click.option(
    "--res",
    "resolutions",
    type=float,
    multiple=True,
    metavar="METRES",
    help="Copy labels at this resolution only (repeatable; every copied sequence must have it). "
    "Default: every label set.",
)
@click.option("--no-labels", is_flag=True, help="Copy no labels.")
@click.option("--overwrite", is_flag=True, help="Replace OUT when it is an earlier export.")
@json_option("the export report")
@storage_options_option
@reports_errors
def command(
    dataset: str,
    out: str,
    zarr_format: str,
    split: str,
    sequences: str | None,
    resolutions: tuple[float, ...],
    no_labels: bool,
    overwrite: bool,
    json_path: str | None,
    storage_options: tuple[str, ...],
) -> None:
    """Copy the dataset DATASET (a path or URL), or the sequences and label resolutions
    selected, to the folder OUT with the same layout (sequences/<id>/radar/cube, ...,
    sequences/<id>/labels/<res>/state, index.parquet), one frame per chunk.

    Zarr v2 copies carry no checksums (Zarr v2 has no crc32c codec) and store
    dimension names as the _ARRAY_DIMENSIONS attribute (xarray's convention)."""
    if no_labels and resolutions:
        raise click.UsageError("give --res or --no-labels, not both")
    seq_ids = None if sequences is None else [s.strip() for s in sequences.split(",") if s.strip()]
    report = export_dataset(
        dataset,
        out,
        zarr_format=int(zarr_format),
        split=None if split == "all" else split,
        sequences=seq_ids,
        resolutions=[] if no_labels else (list(resolutions) or None),
        overwrite=overwrite,
        storage_options=parse_storage_options(storage_options),
    )
    keys = sorted({k for ks in report.resolutions.values() for k in ks}, key=float)
    echo_report(
        json_path,
        report.to_dict(),
        f"exported {len(report.sequences)} sequence(s), {report.frames} frames, labels {keys or 'none'} "
        f"to {report.out} (Zarr v{report.zarr_format}, {report.bytes_written / 1e6:.1f} MB, "
        f"{report.seconds:.1f} s)",
    )
