"""``rdbev export``: copy a dataset (or a subset) as unsharded Zarr v2 for older readers."""

from __future__ import annotations

import click

from rdbev_data.export import export_dataset
from rdbev_data.store import parse_storage_options

from .._common import echo_json, reports_errors, storage_options_option


@click.command(
    "export",
    epilog=(
        "Example: rdbev export out/demo.zarr -o out/demo-v2.zarr --split val --res 0.5  "
        "(then, in zarr-python 2: zarr.open_group('out/demo-v2.zarr', mode='r'))"
    ),
)
@click.argument("dataset")
@click.option(
    "-o",
    "--output",
    "out",
    required=True,
    metavar="OUT",
    help="Folder to write (a new path, or an earlier export with --overwrite).",
)
@click.option(
    "--zarr-format",
    type=click.Choice(["2", "3"]),
    default="2",
    show_default=True,
    help="2: unsharded Zarr v2, Blosc-compressed chunks, no checksums (v2 has no crc32c codec). "
    "3: a subset copy in dataset format 1.0 (sharded, crc32c).",
)
@click.option("--split", help="Copy only the sequences of this split (e.g. val).")
@click.option(
    "--sequences", metavar="ID,ID...", help="Copy only these sequences (comma separated)."
)
@click.option(
    "--res",
    "resolutions",
    multiple=True,
    metavar="METRES",
    help="Copy labels at this resolution only (repeatable; every copied sequence must have it). "
    "Default: every label set.",
)
@click.option("--no-labels", is_flag=True, help="Copy no labels.")
@click.option("--overwrite", is_flag=True, help="Replace OUT when it is an earlier export.")
@click.option("--json", "as_json", is_flag=True, help="Print the export report as JSON.")
@storage_options_option
@reports_errors
def command(
    dataset: str,
    out: str,
    zarr_format: str,
    split: str | None,
    sequences: str | None,
    resolutions: tuple[str, ...],
    no_labels: bool,
    overwrite: bool,
    as_json: bool,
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
        split=split,
        sequences=seq_ids,
        resolutions=[] if no_labels else (list(resolutions) or None),
        overwrite=overwrite,
        storage_options=parse_storage_options(storage_options),
    )
    if as_json:
        echo_json(report.to_dict())
        return
    keys = sorted({k for ks in report.resolutions.values() for k in ks}, key=float)
    click.echo(
        f"exported {len(report.sequences)} sequence(s), {report.frames} frames, labels {keys or 'none'} "
        f"to {report.out} (Zarr v{report.zarr_format}, {report.bytes_written / 1e6:.1f} MB, "
        f"{report.seconds:.1f} s)"
    )
