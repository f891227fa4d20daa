"""``rdbev demo``."""

from __future__ import annotations

import click

from rdbev_data.demo import BEYOND_PAPER_NOTE, DemoOptions, run_demo

from .._common import reports_errors


@click.command("demo")
@click.argument("out_dir", default="demo_out", type=click.Path(file_okay=False))
@click.option("--sequences", type=int, default=DemoOptions.sequences, show_default=True)
@click.option(
    "--seconds",
    type=float,
    default=DemoOptions.seconds,
    show_default=True,
    help="Length of each simulated sequence.",
)
@click.option("--epochs", type=int, default=DemoOptions.epochs, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--full", is_flag=True, help="Train the default (3.2M) model, on a GPU when present.")
@reports_errors
def command(
    out_dir: str, sequences: int, seconds: float, epochs: int, seed: int, full: bool
) -> None:
    """Run the whole pipeline on simulated data: simulate -> ingest -> labels (0.5 m) ->
    baselines -> train -> predict -> evaluate, writing tables and figures to OUT_DIR.

    Re-running reuses every finished step.

    Example: rdbev demo demo_out
    """
    options = DemoOptions(sequences=sequences, seconds=seconds, epochs=epochs, seed=seed, full=full)
    result = run_demo(out_dir, options, log=click.echo)
    click.echo("")
    click.echo("Main table (val split, 0.5 m grid, inside M_sup):")
    click.echo(result.main_table)
    click.echo(BEYOND_PAPER_NOTE)
    click.echo("")
    click.echo(result.band_table)
    click.echo("")
    if result.model_beats_baselines:
        click.echo("The learned model is above every baseline in AP.")
    else:
        click.echo(
            "NOTE: the learned model is NOT above these baselines in AP in this run: "
            + "; ".join(result.below)
            + ". Train longer (--epochs) or simulate more data (--sequences/--seconds)."
        )
    click.echo(
        f"tables: {out_dir}/results.md, {out_dir}/results.json; figures: {', '.join(result.figures)}"
    )
