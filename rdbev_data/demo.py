"""``rdbev demo``: the whole pipeline on simulated data, in one folder.

simulate -> ingest -> labels (0.5 m) -> the four baselines -> train the model -> predict
-> evaluate -> tables (Markdown + JSON) and figures.  The baselines are the paper's two
(random prior, range energy) and two beyond the paper (delay-and-sum beamforming over the
rx antennas, and the train split's occupied frequency per cell); the result says plainly
which of them the model is not above.  Each step writes into
``OUT_DIR`` and is skipped when its output is already complete, so re-running the
demo reuses what is done (and finishes an interrupted run).

Layout of ``OUT_DIR``: ``sim/`` (raw logs, rig.toml, truth), ``dataset.zarr``,
``preds/<method>.zarr``, ``runs/<preset>/`` (checkpoint, history),
``results.json``, ``results.md``, ``figures/`` (PR curves, a qualitative frame).
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .config import load_rig
from .errors import DatasetError, RdbevError
from .model import DEFAULT_INPUT_NORM

__all__ = ["BASELINES", "DemoOptions", "DemoResult", "run_demo"]

Log = Callable[[str], None]


# (method, beyond the paper): the baselines the demo runs, in its table's order.
BASELINES = (
    ("random-prior", False),
    ("range-energy", False),
    ("beamform", True),
    ("cell-prior", True),
)


@dataclass(frozen=True)
class DemoOptions:
    """What the demo simulates and trains.  ``full`` uses the default (3.2M) model on a
    GPU when one is present; otherwise the tiny preset trains on the CPU.

    ``lift`` "polar" (the model's default: beams from the rig's steering vectors, each
    BEV cell sampling them at its own range and azimuth); the paper's fully learned
    projection (``lift="learned"``) lost to a delay-and-sum beamformer on these
    simulations.  ``input_norm`` None takes the lift's own ("frame" for polar).
    ``augment`` "mirror" (left-right mirrored samples) and ``lr`` 1e-3 rather than the
    paper's 1e-4 without augmentation, because the demo trains for minutes on a CPU, not
    50 epochs; 6 epochs keep training within about 5 minutes on 2 CPU cores.  Six
    sequences: two val sequences make the table less the luck of one scene
    (measurements in docs/RESULTS.md)."""

    sequences: int = 6
    seconds: float = 8.0
    seed: int = 0
    res_m: float = 0.5
    epochs: int = 6
    preset: str = "tiny"
    device: str = "cpu"
    batch_size: int = 4
    lr: float = 1e-3
    lift: str = "polar"
    input_norm: str | None = None
    augment: str = "mirror"
    full: bool = False


@dataclass
class DemoResult:
    out_dir: str
    results: list[dict[str, Any]]
    main_table: str
    band_table: str
    model_beats_baselines: bool
    below: list[str] = field(default_factory=list)
    steps: dict[str, str] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    figures: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _step(name: str, result: DemoResult, log: Log) -> Callable[[Callable[[], bool]], None]:
    def run(fn: Callable[[], bool]) -> None:
        start = time.perf_counter()
        did = fn()
        elapsed = time.perf_counter() - start
        result.steps[name] = "done" if did else "reused"
        result.timings_s[name] = round(elapsed, 2)
        log(f"[{name}] {'done' if did else 'already done, reused'} ({elapsed:.1f} s)")

    return run


def _dataset_complete(path: Path) -> bool:
    from .store import open_dataset

    if not (path / "index.parquet").is_file():
        return False
    try:
        return open_dataset(path).index().num_rows > 0
    except (RdbevError, OSError):
        return False


def _preds_complete(path: Path) -> bool:
    from .eval import open_predictions

    if not path.exists():
        return False
    try:
        open_predictions(path)
    except (RdbevError, OSError):
        return False
    return True


def run_demo(
    out_dir: str | Path, options: DemoOptions = DemoOptions(), log: Log = print
) -> DemoResult:
    """Run (or finish) the demo in ``out_dir``; see the module docstring."""
    from .eval import band_table, evaluate, main_table, run_baseline, write_plots
    from .ingest import IngestOptions, ingest
    from .labels import build_labels
    from .sim import simulate
    from .store import open_dataset

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sim_dir = out / "sim"
    dataset = out / "dataset.zarr"
    preds_dir = out / "preds"
    figures = out / "figures"
    result = DemoResult(str(out), [], "", "", False)
    res_key = f"{options.res_m:g}"

    def do_sim() -> bool:
        if (sim_dir / "simulation.json").is_file():
            return False
        # simulation.json is written last: without it a partial folder is simulated again.
        simulate(
            sim_dir,
            sequences=options.sequences,
            seconds=options.seconds,
            seed=options.seed,
            overwrite=True,
        )
        return True

    def do_ingest() -> bool:
        if _dataset_complete(dataset):
            return False
        logs = sorted(p for p in sim_dir.iterdir() if p.suffix == ".mcap")
        ingest(logs, dataset, IngestOptions(rig=load_rig(sim_dir / "rig.toml")))
        return True

    def do_labels() -> bool:
        if res_key in open_dataset(dataset).label_resolutions():
            return False
        build_labels(dataset, options.res_m)
        return True

    def do_baselines() -> bool:
        did = False
        for method, _ in BASELINES:
            path = preds_dir / f"{method}.zarr"
            if not _preds_complete(path):
                run_baseline(dataset, options.res_m, method, path, split="val", overwrite=True)
                did = True
        return did

    preset = "default" if options.full else options.preset
    run_dir = out / "runs" / preset
    model_preds = preds_dir / f"model-{preset}.zarr"

    def do_train() -> bool:
        from .model import train

        history = run_dir / "history.json"
        if history.is_file():
            done = json.loads(history.read_text())
            if not _same_run(done, options, preset):
                # An earlier demo trained with other settings (another version or other
                # options): its run and predictions are redone, not resumed.
                log(f"[train] {run_dir} was trained with other settings; training again")
                shutil.rmtree(run_dir)
                shutil.rmtree(model_preds, ignore_errors=True)
            elif len(done["epochs"]) >= options.epochs:
                return False
        train(
            dataset,
            run_dir,
            res_m=options.res_m,
            preset=preset,
            lift=options.lift,
            epochs=options.epochs,
            batch_size=options.batch_size,
            lr=options.lr,
            seed=options.seed,
            input_norm=options.input_norm,
            augment=options.augment,
            device="auto" if options.full else options.device,
            resume=(run_dir / "checkpoint.pt").is_file(),
            progress=False,
        )
        return True

    def do_predict() -> bool:
        from .model import predict

        if _preds_complete(model_preds):
            return False
        predict(
            run_dir,
            dataset,
            "val",
            out=model_preds,
            device="auto" if options.full else options.device,
            progress=False,
        )
        return True

    _step("simulate", result, log)(do_sim)
    _step("ingest", result, log)(do_ingest)
    _step("labels", result, log)(do_labels)
    _step("baselines", result, log)(do_baselines)
    _step("train", result, log)(do_train)
    _step("predict", result, log)(do_predict)

    start = time.perf_counter()
    stores = [preds_dir / f"{method}.zarr" for method, _ in BASELINES] + [model_preds]
    evals = [evaluate(dataset, store, options.res_m, "val") for store in stores]
    result.results = [e.to_dict() for e in evals]
    result.main_table = _mark_beyond_paper(main_table(evals, fmt="markdown", digits=3), evals)
    result.band_table = band_table(evals[-1], fmt="markdown", digits=3)
    model_ap = evals[-1].ap if evals[-1].ap is not None else float("nan")
    result.below = [e.method for e in evals[:-1] if not (e.ap is not None and model_ap > e.ap)]
    result.model_beats_baselines = not result.below
    figures.mkdir(exist_ok=True)
    result.figures.extend(str(p) for p in write_plots(evals, figures))
    result.figures.extend(_qualitative(dataset, model_preds, options.res_m, figures))
    result.timings_s["evaluate"] = round(time.perf_counter() - start, 2)
    (out / "results.json").write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    (out / "results.md").write_text(
        "# rdbev demo results\n\n## Main table (val, 0.5 m)\n\n"
        + result.main_table
        + "\n\n"
        + BEYOND_PAPER_NOTE
        + "\n\n## Bands (model)\n\n"
        + result.band_table
        + "\n"
    )
    return result


BEYOND_PAPER_NOTE = (
    "\\* beyond the paper: delay-and-sum (Bartlett) beamforming over the rx antennas, and "
    "the train split's occupied frequency per cell."
)


def _mark_beyond_paper(table: str, evals: list[Any]) -> str:
    """The main table with each row of a baseline beyond the paper marked ``*``."""
    marked = {e.method for e, (_, beyond) in zip(evals, BASELINES, strict=False) if beyond}
    lines = []
    for line in table.splitlines():
        for method in marked:
            if line.startswith(f"| {method} |"):
                line = line.replace(f"| {method} |", f"| {method} \\* |", 1)
        lines.append(line)
    return "\n".join(lines)


def _same_run(history: Any, options: DemoOptions, preset: str) -> bool:
    """Whether a run's ``history.json`` was started with the settings of ``options``."""
    try:
        model, tcfg = history["model_config"], history["train_config"]
        return bool(
            isinstance(history["epochs"], list)
            and model["preset"] == preset
            and model.get("lift") == options.lift
            and model["input_norm"] == (options.input_norm or DEFAULT_INPUT_NORM[options.lift])
            and model["grid"]["res_m"] == options.res_m
            and tcfg["epochs"] == options.epochs
            and tcfg["batch_size"] == options.batch_size
            and tcfg["lr"] == options.lr
            and tcfg["seed"] == options.seed
            and tcfg.get("augment", "none") == options.augment
        )
    except (KeyError, TypeError):
        return False


def _qualitative(dataset: Path, preds: Path, res_m: float, figures: Path) -> list[str]:
    """One qualitative figure of a val frame (needs the viz extra)."""
    from .store import open_dataset
    from .viz import FrameRef, draw_frame

    ds = open_dataset(dataset)
    val = ds.sequences("val")
    if not val:
        raise DatasetError(f"{dataset}: no val sequence to draw")
    seq = val[0]
    path = figures / "qualitative.png"
    draw_frame(ds, FrameRef(seq.id, seq.n_frames // 2), path, res=res_m, preds=preds, baseline=True)
    return [str(path)]
