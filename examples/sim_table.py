"""The model against the baselines on several simulations, each run exactly as the demo.

    python examples/sim_table.py -o /tmp/sims demo=6x8s@0 a=4x8s@0 b=4x8s@1 c=4x8s@2 d=12x3s@0

Each ``NAME=SEQUENCESxSECONDSs@SEED`` is one ``rdbev demo`` (simulate, ingest, labels at
0.5 m, the four baselines, the tiny model with the demo's settings, predict, evaluate)
in ``OUT/NAME``; a finished one is reused.  Prints two Markdown tables, val AP per
simulation (model, the four baselines, the model's ratio to beamforming and to range
energy) and the per-band APs of the model and of beamforming, and writes both with every
evaluation to ``OUT/sim_table.json``.  ``--epochs``, ``--preset``, ``--lift`` and
``--input-norm`` change the demo's training settings for every simulation; ``--data-from DIR`` links each
simulation's logs, dataset and baseline predictions from an earlier run's ``DIR/NAME``
instead of simulating again (to train another model on the same data):

    python examples/sim_table.py -o /tmp/sims-learned --lift learned --input-norm log \
        --data-from /tmp/sims demo=6x8s@0 a=4x8s@0
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from rdbev_cli import rename_options

from rdbev_data.demo import BASELINES, DemoOptions, run_demo
from rdbev_data.errors import RdbevError

# The old spelling still works, with the CLI's one-line deprecation warning on stderr.
RENAMED = {"--out": "--output"}

_SPEC = re.compile(r"^(?P<name>[\w.-]+)=(?P<n>\d+)x(?P<s>[\d.]+)s@(?P<seed>\d+)$")


def parse_spec(text: str) -> tuple[str, int, float, int]:
    """``NAME=NxSs@SEED`` -> (name, sequences, seconds, seed)."""
    match = _SPEC.match(text)
    if match is None:
        raise SystemExit(f"error: simulation {text!r} is not NAME=SEQUENCESxSECONDSs@SEED")
    return match["name"], int(match["n"]), float(match["s"]), int(match["seed"])


def _ap(result: dict[str, Any]) -> float | None:
    ap = result.get("ap")
    return None if ap is None else float(ap)


def _fmt(value: float | None, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def link_data(source: Path, target: Path) -> None:
    """Symlink the logs, dataset and baseline stores of the demo folder ``source`` into
    ``target`` (which keeps its own model run and predictions)."""
    if not (source / "dataset.zarr").is_dir():
        raise SystemExit(f"error: {source} holds no dataset.zarr to reuse; run it first")
    (target / "preds").mkdir(parents=True, exist_ok=True)
    links = [Path("sim"), Path("dataset.zarr")] + [
        Path("preds") / f"{method}.zarr" for method, _ in BASELINES
    ]
    for rel in links:
        if not (target / rel).exists() and (source / rel).exists():
            (target / rel).symlink_to((source / rel).resolve())


def run(
    out: Path, specs: list[str], options: DemoOptions, data_from: Path | None = None
) -> list[dict[str, Any]]:
    rows = []
    for text in specs:
        name, sequences, seconds, seed = parse_spec(text)
        print(f"== {name}: {sequences} x {seconds:g} s, seed {seed}", file=sys.stderr)
        if data_from is not None:
            link_data(data_from / name, out / name)
        opts = replace(options, sequences=sequences, seconds=seconds, seed=seed)
        result = run_demo(out / name, opts, log=lambda line: print(line, file=sys.stderr))
        evals = result.results
        aps = {method: _ap(r) for (method, _), r in zip(BASELINES, evals, strict=False)}
        model = evals[-1]
        rows.append(
            {
                "simulation": name,
                "sequences": sequences,
                "seconds": seconds,
                "seed": seed,
                "model": _ap(model),
                **aps,
                "lift": options.lift,
                "train_s": result.timings_s.get("train"),
                "bands": {
                    "model": {k: b.get("ap") for k, b in model["bands"].items()},
                    "beamform": {k: b.get("ap") for k, b in evals[2]["bands"].items()},
                },
                "below": result.below,
            }
        )
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    def ratio(a: float | None, b: float | None) -> str:
        return "-" if a is None or not b else f"{a / b:.1f}x"

    lines = [
        "| simulation | model | beamform (A+B) | range-energy | cell prior | random prior "
        "| model / beamform | model / range-energy |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        sim = f"{r['simulation']} ({r['sequences']} x {r['seconds']:g} s, seed {r['seed']})"
        lines.append(
            f"| {sim} | {_fmt(r['model'])} | {_fmt(r['beamform'])} | {_fmt(r['range-energy'])} "
            f"| {_fmt(r['cell-prior'])} | {_fmt(r['random-prior'])} "
            f"| {ratio(r['model'], r['beamform'])} | {ratio(r['model'], r['range-energy'])} |"
        )
    bands = list(rows[0]["bands"]["model"]) if rows else []
    lines += [
        "",
        "| simulation | " + " | ".join(f"{b} model / beamform" for b in bands) + " |",
        "|---|" + "---:|" * len(bands),
    ]
    for r in rows:
        cells = [
            f"{_fmt(r['bands']['model'].get(b), 2)} / {_fmt(r['bands']['beamform'].get(b), 2)}"
            for b in bands
        ]
        lines.append(f"| {r['simulation']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("specs", nargs="+", metavar="NAME=NxSs@SEED")
    parser.add_argument(
        "-o", "--output", metavar="OUT", required=True, help="one demo folder per simulation"
    )
    parser.add_argument("--epochs", type=int, default=DemoOptions.epochs)
    parser.add_argument("--preset", default=DemoOptions.preset, choices=["tiny", "default"])
    parser.add_argument("--lift", default=DemoOptions.lift, choices=["polar", "learned"])
    parser.add_argument(
        "--input-norm", choices=["rms", "frame", "log"], help="default: the lift's own"
    )
    parser.add_argument("--data-from", type=Path, help="reuse logs and datasets of DIR/NAME")
    args = parser.parse_args(rename_options(sys.argv[1:] if argv is None else argv, RENAMED))
    for spec in args.specs:
        parse_spec(spec)
    out = Path(args.output)
    try:
        options = DemoOptions(
            epochs=args.epochs, preset=args.preset, lift=args.lift, input_norm=args.input_norm
        )
        rows = run(out, args.specs, options, args.data_from)
    except RdbevError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    text = markdown(rows)
    print(text)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sim_table.json").write_text(json.dumps({"rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
