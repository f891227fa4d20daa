"""``rdbev validate``: check a dataset against its schemas, shapes and checksums."""

from __future__ import annotations

import sys

import click

from rdbev_data.store import dataset_warnings, parse_storage_options, validate_dataset

from .._common import echo_json, reports_errors, storage_options_option


@click.command(
    "validate", epilog="Example: rdbev validate out/demo.zarr  (exit 0 when valid, 1 with problems)"
)
@click.argument("dataset")
@click.option("--no-data", is_flag=True, help="Skip reading every chunk (no checksum check; fast).")
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help='Print {"valid": ..., "problems": [...], "warnings": [...]} as JSON.',
)
@storage_options_option
@reports_errors
def command(dataset: str, no_data: bool, as_json: bool, storage_options: tuple[str, ...]) -> None:
    """Check the dataset DATASET (a path or URL): records against the JSON Schemas,
    array shapes, dtypes and offsets, the index against the arrays, and every
    chunk's crc32c checksum.  Warnings (temporary files of killed writers) are
    printed too but leave the dataset valid."""
    options = parse_storage_options(storage_options)
    problems = validate_dataset(dataset, options, check_data=not no_data)
    warnings = dataset_warnings(dataset, options)
    if as_json:
        echo_json({"valid": not problems, "problems": problems, "warnings": warnings})
    elif problems:
        click.echo(f"invalid: {dataset}: {len(problems)} problem(s)")
        for problem in problems:
            click.echo(f"  {problem}")
    else:
        checked = "records, shapes, index" + ("" if no_data else " and every checksum")
        click.echo(f"valid: {dataset} ({checked})")
    if not as_json:
        for warning in warnings:
            click.echo(f"  warning: {warning}")
    sys.exit(1 if problems else 0)
