"""``rdbev eval``: AP, IoU, UHR and band tables of predictions stores, as in the paper."""

from __future__ import annotations

import click

from rdbev_data.eval import evaluate, format_report, open_dataset_arg
from rdbev_data.store import parse_storage_options

from .._common import (
    Command,
    echo_json,
    json_option,
    reports_errors,
    res_option,
    split_option,
    storage_options_option,
    text_wanted,
)


@click.command("eval", cls=Command)
@click.argument("dataset")
@click.argument("preds", nargs=-1, required=True)
@res_option()
@split_option("Frames to score.")
@json_option("the full results (with PR curves)")
@click.option("--markdown", is_flag=True, help="Print Markdown tables instead of plain text.")
@click.option(
    "--plots",
    "plots_dir",
    type=click.Path(file_okay=False),
    help="Write PR-curve PNGs into this folder (needs the viz extra).",
)
@click.option(
    "--digits",
    type=click.IntRange(1, 6),
    default=2,
    show_default=True,
    help="Decimals in the tables (the paper uses 2).",
)
@storage_options_option
@reports_errors
def command(
    dataset: str,
    preds: tuple[str, ...],
    res: float,
    split: str,
    json_path: str | None,
    markdown: bool,
    plots_dir: str | None,
    digits: int,
    storage_options: tuple[str, ...],
) -> None:
    """Evaluate predictions stores against DATASET's labels on a split.

    With one PREDS, print the main table (Method | AP | IoU | UHR) and the band table
    (Band | AP | IoU | pos_frac); with several, one main table comparing them.  AP is
    over all M_sup cells of the split, IoU and UHR at the single threshold maximising
    F1.  DATASET and PREDS may be paths or URLs the store can open.  The JSON is one
    object for one PREDS and a list for several.

    \b
    Examples:
      rdbev eval drive.zarr preds_model.zarr --res 0.5
      rdbev eval drive.zarr prior.zarr energy.zarr model.zarr --markdown --plots figs/
      rdbev eval drive.zarr model.zarr --json results.json
    """
    options = parse_storage_options(storage_options) or None
    ds = open_dataset_arg(dataset, options)
    results = [evaluate(ds, path, res, split, storage_options=options) for path in preds]
    if json_path:  # first, so that a failing --plots loses no results
        data = [r.to_dict(include_curves=True) for r in results]
        echo_json(data[0] if len(data) == 1 else data, json_path)
    if plots_dir:
        from rdbev_data.eval.plots import write_plots

        for path in write_plots(results, plots_dir):
            click.echo(f"wrote {path}", err=True)
    if text_wanted(json_path):
        click.echo(format_report(results, "markdown" if markdown else "text", digits))
