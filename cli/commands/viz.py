"""``rdbev viz``."""

from __future__ import annotations

import click

from rdbev_data.store import open_dataset
from rdbev_data.viz import draw_chirps, draw_frame, parse_frame_ref

from .._common import Command, echo_report, json_option, output_option, reports_errors, res_option


@click.command("viz", cls=Command)
@click.argument("dataset")
@click.option("--frame", "frame_ref", required=True, help="SEQUENCE_ID:INDEX of the frame to draw.")
@res_option()
@click.option("--preds", type=click.Path(exists=True), help="Predictions store to show.")
@click.option("--baseline", is_flag=True, help="Add the range-energy baseline panel.")
@click.option("--points", is_flag=True, help="Add the LiDAR points in BEV.")
@click.option(
    "--chirps",
    is_flag=True,
    help="Chirp figure: RD of chirp A and B, predictions of A/B/A+B models.",
)
@click.option(
    "--preds-a",
    type=click.Path(exists=True),
    help="With --chirps: predictions of the A-only model.",
)
@click.option(
    "--preds-b",
    type=click.Path(exists=True),
    help="With --chirps: predictions of the B-only model.",
)
@click.option(
    "--preds-ab", type=click.Path(exists=True), help="With --chirps: predictions of the A+B model."
)
@output_option("PNG file to write.", path_type=click.Path(dir_okay=False))
@json_option("what was drawn")
@reports_errors
def command(
    dataset: str,
    frame_ref: str,
    res: float,
    preds: str | None,
    baseline: bool,
    points: bool,
    chirps: bool,
    preds_a: str | None,
    preds_b: str | None,
    preds_ab: str | None,
    output: str,
    json_path: str | None,
) -> None:
    """Draw figures like the paper's for one frame.

    Example: rdbev viz drive.zarr --frame seq_0000-000:10 --preds preds.zarr --baseline -o fig.png
    """
    ds = open_dataset(dataset)
    ref = parse_frame_ref(frame_ref)
    if chirps:
        given = {"A": preds_a, "B": preds_b, "AB": preds_ab or preds}
        info = draw_chirps(ds, ref, output, res=res, preds={k: v for k, v in given.items() if v})
    else:
        info = draw_frame(ds, ref, output, res=res, preds=preds, baseline=baseline, points=points)
    echo_report(json_path, info, f"wrote {output} ({info['size_px'][0]}x{info['size_px'][1]} px)")
