"""``rdbev train``: train the reference RD-to-BEV model (needs the torch extra)."""

from __future__ import annotations

from typing import Any

import click

from rdbev_data.model import AMP_MODES, AUGMENTS, INPUT_NORMS, LIFTS, PRESETS, RD_ABLATIONS

from .._common import (
    Command,
    choice_option,
    device_option,
    echo_report,
    json_option,
    loader_workers_option,
    no_progress_option,
    output_option,
    reports_errors,
    storage_options_option,
)


@click.command("train", cls=Command, renamed={"--out": "--output", "--workers": "--loader-workers"})
@click.argument("dataset")
@click.option(
    "--res", "res_m", type=float, help="Label resolution in metres: 0.5 (default), 0.4, 0.35."
)
@choice_option(
    "--lift",
    choices=LIFTS,
    help="RD-to-BEV lift: polar (default: beams from the rig's steering vectors, sampled "
    "at each cell's range and azimuth) or learned (the paper's fully learned projection).",
)
@click.option(
    "--chirps",
    help="Chirps fed to the model: AB (default, A+B), A, B, or any of the rig's chirp "
    "labels separated by commas (A,B,D).",
)
@choice_option(
    "--rd-ablation",
    choices=RD_ABLATIONS,
    help="Collapse the Doppler or range axis of the input (default none).",
)
@choice_option(
    "--input-norm",
    choices=INPUT_NORMS,
    help="Input amplitude normalisation: frame (the polar lift's default: per frame and "
    "chirp, keeps cell strengths), rms (the learned lift's default, the paper: per RD "
    "cell over the antennas) or log (per RD cell, then scaled by the cell's log strength).",
)
@choice_option(
    "--augment",
    choices=AUGMENTS,
    help="Training augmentation: none (default, the paper) or mirror (half the samples "
    "mirrored left-right: conjugated RD cube, labels flipped).",
)
@choice_option("--preset", choices=list(PRESETS), help="Model size (default: default).")
@click.option("--epochs", type=click.IntRange(min=1), help="Epochs (default 50).")
@click.option("--batch-size", type=click.IntRange(min=1), help="Frames per step (default 4).")
@click.option("--lr", type=float, help="Initial AdamW learning rate (default 1e-4).")
@click.option("--seed", type=int, help="Seed of weights, shuffling and workers (default 0).")
@choice_option(
    "--amp",
    choices=AMP_MODES,
    help="Mixed precision on CUDA: auto (default: bf16 if supported, else fp16), none, bf16, fp16.",
)
@device_option
@loader_workers_option
@click.option("--resume", is_flag=True, help="Continue the run in RUN_DIR from its last epoch.")
@no_progress_option
@json_option("the run summary with its history")
@storage_options_option
@output_option(
    "Run folder: checkpoint.pt and history.json go here.",
    name="run_dir",
    path_type=click.Path(file_okay=False),
)
@reports_errors
def command(
    dataset: str,
    run_dir: str,
    no_progress: bool,
    json_path: str | None,
    storage_options: tuple[str, ...],
    **settings: Any,
) -> None:
    """Train the RD-to-BEV model on DATASET's train split, validating on val each epoch.

    Training defaults are the paper's: AdamW, lr 1e-4 with cosine decay, 50 epochs,
    batch 4, masked focal loss over M_sup, labels at 0.5 m.  The network defaults to the
    polar lift; --lift learned is the paper's fully learned projection.  After every
    epoch RUN_DIR holds checkpoint.pt (resumable with --resume, which keeps the run's own
    settings) and history.json (loss and validation AP per epoch).

    \b
    Examples:
      rdbev train drive.zarr --res 0.5 -o runs/ab
      rdbev train drive.zarr --chirps B --preset tiny --epochs 5 --device cpu -o runs/b
      rdbev train drive.zarr --lift learned -o runs/paper
      rdbev train drive.zarr --rd-ablation doppler --res 0.4 -o runs/doppler
      rdbev train drive.zarr -o runs/ab --resume
      rdbev train https://host/drive.zarr --preset tiny -o runs/remote
    """
    from rdbev_data.model import train
    from rdbev_data.store import parse_storage_options

    # Every other option is one of train's keywords, under the same name (--res: res_m).
    result = train(
        dataset,
        run_dir,
        progress=not no_progress,
        storage_options=parse_storage_options(storage_options) or None,
        **settings,
    )
    last = result.history[-1] if result.history else {}
    ap = last.get("val_ap")
    echo_report(
        json_path,
        result.to_dict(),
        f"{result.epochs_done} epochs on {result.device} ({result.n_parameters:,} parameters)"
        f" -> {result.checkpoint}; last val AP " + ("n/a" if ap is None else f"{ap:.4f}"),
    )
