"""``rdbev view``: a sequence as a Rerun recording or a Foxglove MCAP file."""

from __future__ import annotations

import click

from rdbev_data.store import parse_storage_options
from rdbev_data.view import POINT_COLOURS, ViewReport, spawn_viewer, viewer_command, write_view

from .._common import (
    Command,
    echo_report,
    json_option,
    output_option,
    reports_errors,
    res_option,
    sequence_progress,
    storage_options_option,
)


@click.command("view", cls=Command)
@click.argument("dataset")
@click.option("--sequence", "sequence_id", required=True, help="Sequence id to write.")
@click.option("--frames", help="Frames A:B of the sequence (Python slice bounds). [default: all]")
@res_option()
@click.option(
    "--preds", multiple=True, metavar="PREDS", help="Predictions store to show (repeatable)."
)
@click.option("--rx", type=int, help="RD maps of this rx. [default: the mean over rx]")
@click.option(
    "--point-colours",
    type=click.Choice(POINT_COLOURS),
    default="state",
    show_default=True,
    help="Colour LiDAR points by their cell's label state or by height.",
)
@click.option(
    "--no-beamform",
    is_flag=True,
    help="Leave out the beamformed range-azimuth maps (faster on large rigs).",
)
@output_option("OUT.rrd (Rerun) or OUT.mcap (Foxglove).", path_type=click.Path(dir_okay=False))
@click.option("--spawn", is_flag=True, help="Open the .rrd in the Rerun viewer when written.")
@storage_options_option
@json_option("the report")
@reports_errors
def command(
    dataset: str,
    sequence_id: str,
    frames: str | None,
    res: float,
    preds: tuple[str, ...],
    rx: int | None,
    point_colours: str,
    no_beamform: bool,
    output: str,
    spawn: bool,
    storage_options: tuple[str, ...],
    json_path: str | None,
) -> None:
    """Write one sequence of DATASET for Rerun (.rrd) or Foxglove (.mcap).

    Per frame, on the sensors' times: LiDAR points (coloured by label state or height),
    the label grid, the RD magnitude per chirp, the beamformed range-azimuth power, each
    PREDS store's probabilities, the radar HFOV and the rig's radar and LiDAR frames;
    the frame index, split and pairing offset as values and a log line.  Frames are read
    one at a time, so long sequences need no more memory than short ones.  DATASET and
    PREDS may be paths or URLs.

    \b
    Examples:
      rdbev view drive.zarr --sequence seq_0000-000 -o seq0.rrd --spawn
      rdbev view drive.zarr --sequence seq_0000-000 --frames 0:200 --preds model.zarr -o seq0.mcap
    """
    if spawn:
        viewer_command(output)
    options = parse_storage_options(storage_options) or None
    with sequence_progress("view", json_path) as progress:
        report = write_view(
            dataset,
            sequence_id,
            output,
            frames=frames,
            res=res,
            preds=preds,
            rx=rx,
            point_colours=point_colours,
            beamform=not no_beamform,
            storage_options=options,
            progress=lambda done, total: progress(sequence_id, done, total),
        )
    echo_report(json_path, report.to_dict(), _text(report))
    if spawn:
        spawn_viewer(report.path)


def _text(report: ViewReport) -> str:
    shown = ["points", "RD"]
    if report.labels:
        shown.append("labels")
    if report.range_azimuth:
        shown.append("range-azimuth")
    shown += [f"predictions {name}" for name in report.predictions]
    lines = [
        f"wrote {report.path} ({report.format}, {report.size_bytes / 1e6:.1f} MB): "
        f"{report.sequence_id} ({report.split}) frames {report.first_frame}..{report.last_frame} "
        f"({report.frames}), {sum(report.messages.values())} messages: {', '.join(shown)}"
    ]
    lines += [f"note: {note}" for note in report.notes]
    return "\n".join(lines)
