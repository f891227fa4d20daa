"""``rdbev info``: summarise a dataset, as text, JSON or a Markdown dataset card."""

from __future__ import annotations

from pathlib import Path

import click

from rdbev_data.store import (
    dataset_card,
    dataset_summary,
    open_dataset,
    parse_storage_options,
    summary_text,
)

from .._common import echo_json, reports_errors, storage_options_option


@click.command(
    "info",
    epilog="Example: rdbev info out/demo.zarr --json; rdbev info https://host/demo.zarr --markdown -o CARD.md",
)
@click.argument("dataset")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("--markdown", is_flag=True, help="Print (or write with -o) a Markdown dataset card.")
@click.option(
    "-o", "--output", type=click.Path(dir_okay=False, path_type=Path), help="Write to this file."
)
@storage_options_option
@reports_errors
def command(
    dataset: str,
    as_json: bool,
    markdown: bool,
    output: Path | None,
    storage_options: tuple[str, ...],
) -> None:
    """Summarise the dataset DATASET (a path or URL): format, rig, frames per split,
    sequences and label resolutions."""
    if as_json and markdown:
        raise click.UsageError("give --json or --markdown, not both")
    ds = open_dataset(dataset, parse_storage_options(storage_options))
    if as_json:
        echo_json(dataset_summary(ds), str(output) if output else None)
        return
    text = dataset_card(ds) if markdown else summary_text(dataset_summary(ds))
    if output:
        output.write_text(text if text.endswith("\n") else text + "\n", encoding="utf-8")
    else:
        click.echo(text)
