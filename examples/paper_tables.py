"""Reproduce the paper's ablation tables: chirp configuration, RD structure, resolution.

    python examples/paper_tables.py drive.zarr -o runs/paper --epochs 50
    python examples/paper_tables.py sim.zarr -o /tmp/paper --preset tiny --epochs 10 \
        --lr 1e-3 --augment mirror --device cpu --markdown   # docs/RESULTS.md

The dataset needs labels at 0.5, 0.4 and 0.35 m (``rdbev labels DATASET --res 0.4`` ...).
Seven runs, each trained, predicted on the val split and evaluated with
:func:`rdbev_data.eval.evaluate`; the A+B / full RD / 0.5 m run is shared by the three
tables.  A finished run in OUT/runs is reused and an interrupted one resumed, so rerunning
the script only does what is missing (a run started with other settings is an error:
choose another --output).  Prints the tables
(Chirp configuration | AP | IoU; Variant | AP | IoU | UHR; Resolution | AP | IoU), with
``--markdown`` as Markdown beside the paper's numbers, and writes OUT/tables.json with
every evaluation.  ``--lift`` picks the network (polar by default, learned = the paper's
projection); ``--input-norm`` defaults to the lift's own.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rdbev_cli import rename_options

from rdbev_data.errors import RdbevError

# The old spelling still works, with the CLI's one-line deprecation warning on stderr.
RENAMED = {"--out": "--output", "--workers": "--loader-workers"}

# Options passed on to train() as given (named as train() names them).
MODEL_OPTIONS = ("preset", "lift", "input_norm")
TRAIN_OPTIONS = ("augment", "epochs", "batch_size", "lr", "seed", "device", "loader_workers")

# run name -> (chirps, rd_ablation, res_m)
RUNS: dict[str, tuple[str, str, float]] = {
    "ab-full-0.5": ("AB", "none", 0.5),
    "a-full-0.5": ("A", "none", 0.5),
    "b-full-0.5": ("B", "none", 0.5),
    "ab-doppler-0.5": ("AB", "doppler", 0.5),
    "ab-range-0.5": ("AB", "range", 0.5),
    "ab-full-0.4": ("AB", "none", 0.4),
    "ab-full-0.35": ("AB", "none", 0.35),
}
CHIRP_ROWS = [("A-only", "a-full-0.5"), ("B-only", "b-full-0.5"), ("A+B", "ab-full-0.5")]
RD_ROWS = [
    ("Full RD", "ab-full-0.5"),
    ("Doppler-collapsed", "ab-doppler-0.5"),
    ("Range-collapsed", "ab-range-0.5"),
]
RES_ROWS = [("0.5 m", "ab-full-0.5"), ("0.4 m", "ab-full-0.4"), ("0.35 m", "ab-full-0.35")]
# The paper's tables (AP, IoU[, UHR]) for the same rows, printed beside ours with --markdown.
PAPER: dict[str, tuple[float, ...]] = {
    "A-only": (0.28, 0.19),
    "B-only": (0.34, 0.23),
    "A+B": (0.36, 0.24),
    "Full RD": (0.36, 0.24, 0.11),
    "Doppler-collapsed": (0.29, 0.20, 0.12),
    "Range-collapsed": (0.08, 0.07, 0.25),
    "0.5 m": (0.36, 0.24),
    "0.4 m": (0.30, 0.21),
    "0.35 m": (0.27, 0.19),
}


def _num(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def table(title: str, header: Sequence[str], rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in [list(header), *rows]) for i in range(len(header))]

    def line(cells: Sequence[str]) -> str:
        rest = [c.rjust(w) for c, w in zip(cells[1:], widths[1:], strict=True)]
        return "  ".join([cells[0].ljust(widths[0]), *rest])

    rule = "-" * (sum(widths) + 2 * (len(widths) - 1))
    return "\n".join([title, rule, line(header), rule, *[line(r) for r in rows], rule])


def run_all(args: argparse.Namespace, names: Sequence[str]) -> dict[str, Any]:
    from rdbev_data.eval import evaluate
    from rdbev_data.model import predict, train

    out = Path(args.output)
    results = {}
    for name in names:
        chirps, rd_ablation, res_m = RUNS[name]
        run_dir = out / "runs" / name
        resume = (run_dir / "checkpoint.pt").exists()
        print(f"== {name}: chirps {chirps}, RD {rd_ablation}, {res_m} m", file=sys.stderr)
        # resume=True finishes an interrupted run and is a no-op for a finished one; it
        # refuses a run started with other settings (then choose another --output)
        train(
            args.dataset,
            run_dir,
            res_m=res_m,
            chirps=chirps,
            rd_ablation=rd_ablation,
            resume=resume,
            progress=not args.quiet,
            **{name: getattr(args, name) for name in MODEL_OPTIONS + TRAIN_OPTIONS},
        )
        preds = predict(
            run_dir,
            args.dataset,
            "val",
            out=out / "preds" / f"{name}.zarr",
            device=args.device,
            loader_workers=args.loader_workers,
            overwrite=True,
            progress=False,
        )
        results[name] = evaluate(args.dataset, preds, res_m, "val")
    return results


def format_tables(results: dict[str, Any]) -> str:
    chirp = [[label, _num(results[n].ap), _num(results[n].iou)] for label, n in CHIRP_ROWS]
    rd = [
        [label, _num(results[n].ap), _num(results[n].iou), _num(results[n].uhr)]
        for label, n in RD_ROWS
    ]
    res = [[label, _num(results[n].ap), _num(results[n].iou)] for label, n in RES_ROWS]
    return "\n\n".join(
        [
            table(
                "Chirp configuration analysis (0.5 m)",
                ["Chirp configuration", "AP ↑", "IoU ↑"],
                chirp,
            ),
            table("Effect of RD structure (0.5 m)", ["Variant", "AP ↑", "IoU ↑", "UHR ↓"], rd),
            table("Effect of BEV resolution", ["Resolution", "AP ↑", "IoU ↑"], res),
        ]
    )


def markdown_tables(results: dict[str, Any]) -> str:
    """The three tables in Markdown, each row with the paper's numbers beside ours."""
    parts = []
    for title, rows, metrics in (
        ("Chirp configuration (0.5 m)", CHIRP_ROWS, ("ap", "iou")),
        ("RD structure (0.5 m)", RD_ROWS, ("ap", "iou", "uhr")),
        ("BEV resolution", RES_ROWS, ("ap", "iou")),
    ):
        names = [m.upper() if m != "iou" else "IoU" for m in metrics]
        head = ["", *names, *(f"paper {n}" for n in names)]
        lines = [
            f"**{title}**",
            "",
            "| " + " | ".join(head) + " |",
            "|" + "---|" + "---:|" * (len(head) - 1),
        ]
        for label, run in rows:
            ours = [_num(getattr(results[run], m)) for m in metrics]
            paper = [f"{v:.2f}" for v in PAPER[label]]
            lines.append("| " + " | ".join([label, *ours, *paper]) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dataset", help="dataset with labels at 0.5, 0.4 and 0.35 m")
    parser.add_argument(
        "-o", "--output", metavar="OUT", required=True, help="runs, predictions and tables.json"
    )
    parser.add_argument("--preset", default="default", choices=["default", "tiny"])
    parser.add_argument("--epochs", type=int, default=50)
    parser.add_argument("--batch-size", type=int, default=4)
    parser.add_argument("--lr", type=float, default=1e-4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--lift", default="polar", choices=["polar", "learned"], help="learned: the paper's"
    )
    parser.add_argument(
        "--input-norm",
        default=None,
        choices=["rms", "frame", "log"],
        help="default: the lift's own (rms, the paper's, for learned)",
    )
    parser.add_argument(
        "--augment", default="none", choices=["none", "mirror"], help="none: the paper"
    )
    parser.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    parser.add_argument(
        "--loader-workers", type=int, default=0, help="PyTorch DataLoader processes"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--markdown", action="store_true", help="Markdown beside the paper")
    args = parser.parse_args(rename_options(sys.argv[1:] if argv is None else argv, RENAMED))
    try:
        results = run_all(args, list(RUNS))
    except RdbevError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    text = markdown_tables(results) if args.markdown else format_tables(results)
    print(text)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    summary = {
        "settings": {k: v for k, v in vars(args).items() if k not in ("quiet", "markdown")},
        "runs": {name: results[name].to_dict() for name in RUNS},
    }
    (out / "tables.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
