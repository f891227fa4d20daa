"""``rdbev validate``: check a dataset against its schemas, shapes and checksums."""

from __future__ import annotations

import sys

import click

from rdbev_data.store import dataset_warnings, parse_storage_options, validate_dataset

from .._common import Command, echo_report, json_option, reports_errors, storage_options_option


@click.command(
    "validate",
    cls=Command,
    epilog="Example: rdbev validate out/demo.zarr  (exit 0 when valid, 1 with problems)",
)
@click.argument("dataset")
@click.option("--no-data", is_flag=True, help="Skip reading every chunk (no checksum check; fast).")
@json_option('{"valid": ..., "problems": [...], "warnings": [...]}')
@storage_options_option
@reports_errors
def command(
    dataset: str, no_data: bool, json_path: str | None, storage_options: tuple[str, ...]
) -> None:
    """Check the dataset DATASET (a path or URL): records against the JSON Schemas,
    array shapes, dtypes and offsets, the index against the arrays, and every
    chunk's crc32c checksum.  Warnings (temporary files of killed writers) are
    printed too but leave the dataset valid."""
    options = parse_storage_options(storage_options)
    problems = validate_dataset(dataset, options, check_data=not no_data)
    warnings = dataset_warnings(dataset, options)
    if problems:
        lines = [f"invalid: {dataset}: {len(problems)} problem(s)", *(f"  {p}" for p in problems)]
    else:
        checked = "records, shapes, index" + ("" if no_data else " and every checksum")
        lines = [f"valid: {dataset} ({checked})"]
    lines += [f"  warning: {warning}" for warning in warnings]
    echo_report(
        json_path,
        {"valid": not problems, "problems": problems, "warnings": warnings},
        "\n".join(lines),
    )
    sys.exit(1 if problems else 0)
