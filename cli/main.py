"""Entry point of the ``rdbev`` console script.

Subcommands live in :mod:`rdbev_cli.commands` and are imported only when used, so
``rdbev --help`` stays fast and a command whose optional extra is missing does not
break the others.
"""

from __future__ import annotations

import importlib

import click

from rdbev_data import __version__

# name -> one-line summary; the module rdbev_cli.commands.<name> defines `command`.
COMMANDS: dict[str, str] = {
    "simulate": "Write simulated raw logs (radar cube stream + LiDAR) and their rig.toml.",
    "inspect": "Show what is in raw logs: streams, types, rates, SMS traffic.",
    "ingest": "Decode raw logs, pair radar and LiDAR, split, write a Zarr dataset.",
    "info": "Summarise a dataset (or write its dataset card with --markdown).",
    "validate": "Check a dataset against its schemas, shapes and checksums.",
    "labels": "Build visibility-aware BEV labels at a resolution.",
    "calibrate": "Estimate the radar's mount and time offset from the data; check the rig.",
    "baselines": "Write baseline predictions (random prior, range energy).",
    "train": "Train the reference RD-to-BEV model (needs the torch extra).",
    "predict": "Write a trained model's predictions (needs the torch extra).",
    "eval": "Evaluate predictions: AP, IoU, UHR and bands, as in the paper.",
    "viz": "Draw figures like the paper's (needs the viz extra).",
    "view": "Write a sequence for the Rerun or Foxglove viewer (needs the view extra).",
    "export": "Copy a dataset (or a subset) as unsharded Zarr v2 for older readers.",
    "demo": "Run the whole pipeline on simulated data.",
}


class LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS:
            return None
        module = importlib.import_module(f"rdbev_cli.commands.{cmd_name}")
        command: click.Command = module.command
        return command

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        with formatter.section("Commands"):
            formatter.write_dl([(name, text) for name, text in COMMANDS.items()])


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="rdbev")
def cli() -> None:
    """rdbev: radar range-Doppler to BEV datasets from raw vehicle logs.

    Start with `rdbev demo OUT_DIR`, which simulates logs and runs every stage.
    """


def main() -> None:
    cli()


if __name__ == "__main__":
    main()
