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

from .._common import (
    BARE_JSON_META,
    JSON_STDOUT,
    Command,
    echo_json,
    echo_report,
    json_option,
    output_option,
    reports_errors,
    storage_options_option,
)


@click.command(
    "info",
    cls=Command,
    epilog="Example: rdbev info out/demo.zarr --json summary.json; "
    "rdbev info https://host/demo.zarr --markdown -o CARD.md",
)
@click.argument("dataset")
@json_option("the summary")
@click.option("--markdown", is_flag=True, help="Print (or write with -o) a Markdown dataset card.")
@output_option(
    "Write the text (or the card) to this file, not to stdout.",
    required=False,
    path_type=click.Path(dir_okay=False, path_type=Path),
)
@storage_options_option
@reports_errors
def command(
    dataset: str,
    json_path: str | None,
    markdown: bool,
    output: Path | None,
    storage_options: tuple[str, ...],
) -> None:
    """Summarise the dataset DATASET (a path or URL): format, rig, frames per split,
    sequences and label resolutions."""
    old_json_to_file = bool(output) and click.get_current_context().meta.get(BARE_JSON_META)
    if json_path == JSON_STDOUT and markdown and not output:
        raise click.UsageError(
            "--json - and --markdown both print on stdout: give --json FILE or -o CARD.md"
        )
    ds = open_dataset(dataset, parse_storage_options(storage_options))
    summary = dataset_summary(ds)
    if old_json_to_file:  # the spelling of 0.1 `--json -o FILE`: only the JSON, to FILE
        echo_json(summary, str(output))
        return
    text = dataset_card(ds) if markdown else summary_text(summary)
    if output:
        output.write_text(text if text.endswith("\n") else text + "\n", encoding="utf-8")
        echo_report(json_path, summary, lambda: None)
    else:
        echo_report(json_path, summary, text)
