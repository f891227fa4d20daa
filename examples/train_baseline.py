"""Train the reference RD-to-BEV model through the Python API, predict and evaluate.

    python examples/train_baseline.py drive.zarr --res 0.5 --epochs 50 -o runs/baseline
    python examples/train_baseline.py drive.zarr --preset tiny --epochs 3 --device cpu -o /tmp/run

The same as ``rdbev train`` + ``rdbev predict`` + ``rdbev eval``: the dataset needs
labels at ``--res`` (``rdbev labels DATASET --res 0.5``).  Writes OUT/checkpoint.pt,
OUT/history.json and OUT/preds.zarr, and prints the main table (AP, IoU, UHR).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rdbev_cli import rename_options

from rdbev_data.errors import RdbevError

# The old spelling still works, with the CLI's one-line deprecation warning on stderr.
RENAMED = {"--out": "--output", "--workers": "--loader-workers"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dataset", help="dataset location (with labels at --res)")
    parser.add_argument("--res", type=float, default=0.5, help="label resolution in m (0.5)")
    parser.add_argument("--epochs", type=int, default=50, help="epochs (50, as in the paper)")
    parser.add_argument("-o", "--output", metavar="OUT", required=True, help="run folder")
    parser.add_argument("--preset", default="default", choices=["default", "tiny"])
    parser.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    parser.add_argument(
        "--loader-workers", type=int, default=0, help="PyTorch DataLoader processes"
    )
    args = parser.parse_args(rename_options(sys.argv[1:] if argv is None else argv, RENAMED))

    from rdbev_data.eval import evaluate, format_report
    from rdbev_data.model import predict, train

    try:
        result = train(
            args.dataset,
            args.output,
            res_m=args.res,
            preset=args.preset,
            epochs=args.epochs,
            device=args.device,
            loader_workers=args.loader_workers,
            resume=(Path(args.output) / "checkpoint.pt").exists(),
        )
        preds = predict(
            args.output,
            args.dataset,
            "val",
            out=Path(args.output) / "preds.zarr",
            device=args.device,
            overwrite=True,
        )
        report = evaluate(args.dataset, preds, args.res, "val")
    except RdbevError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"trained {result.epochs_done} epochs ({result.n_parameters:,} parameters)")
    print(format_report([report]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
