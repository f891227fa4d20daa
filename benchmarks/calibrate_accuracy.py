"""Accuracy of ``rdbev calibrate`` on simulations whose rig error is known.

For each seed, three simulated drives (one sequence of ``--seconds`` each, the same scene
per seed) are ingested with the rig file the simulator wrote, labelled at 0.5 m and
calibrated:

- ``wrong``: the radar mounted 2 deg and 0.3 m (left) off the rig file and stamped 60 ms
  late (``rdbev simulate --mount-error yaw_deg=2,y_m=0.3 --clock-offset-ms 60``);
- ``clean``: the rig as the file says;
- ``mirrored``: the rx channels sent in the reverse order (``--mirror-rx``).

It prints each estimate's error against ``simulation.json`` (estimate minus truth) with
the verdicts, and checks the issue's bounds (yaw within 0.25 deg, y within 0.1 m, time
offset within 10 ms; ``recalibrate`` for ``wrong``, ``ok`` for ``clean``, mirrored
found only for ``mirrored``).  For ``wrong`` it then re-ingests the same logs with the
rig ``--write-rig`` wrote, labels them again and compares, before and after:

- the AP of the beamform baseline (``rdbev baselines --method beamform``) against one
  label set for both: the labels of the logs ingested with the simulator's true rig,
  frame by frame on the LiDAR scans both datasets paired (matched by the scan's time).
  Each dataset's own labels (``rdbev eval --split all``) are printed too, but they are
  no before/after comparison: the rig decides which cells lie in the radar's field of
  view (the label wedge turns and shifts with the mount) and which radar frame each scan
  is paired with, so the two APs count different cells and frames.  The true rig's own AP is printed as what a perfect calibration gives;
- the labels' agreement with the radar (the report's ``agreement_db.rig``: mean dB
  above its range gate's median of the radar power on LiDAR-occupied cells at the rig's
  pose).

    python benchmarks/calibrate_accuracy.py --seeds 0 1 2 --seconds 6 --work /tmp/calib-acc
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from rdbev_data.calibrate import calibrate, calibrated_rig, write_rig
from rdbev_data.config import RigConfig, load_rig, with_radar
from rdbev_data.eval import EvalAccumulator, evaluate, open_predictions, run_baseline
from rdbev_data.ingest import IngestOptions, ingest
from rdbev_data.labels import build_labels
from rdbev_data.sim import MountError, SimOptions, simulate
from rdbev_data.store import open_dataset

SCENARIOS: dict[str, SimOptions] = {
    "wrong": SimOptions(mount_error=MountError(yaw_deg=2.0, y_m=0.3), clock_offset_s=0.06),
    "clean": SimOptions(),
    "mirrored": SimOptions(mirror_rx=True),
}
BOUNDS = {"yaw_deg": 0.25, "y_m": 0.1, "time_offset_ms": 10.0}


def _dataset(logs: Path, out: Path, rig_path: Path) -> Path:
    if out.exists():
        shutil.rmtree(out)
    ingest(sorted(logs.glob("*.mcap")), out, IngestOptions(rig=load_rig(rig_path)))
    build_labels(out, 0.5)
    return out


def _truth(logs: Path) -> dict[str, float]:
    errors = json.loads((logs / "simulation.json").read_text())["rig_errors"]
    return {**errors["true_radar"], "time_offset_ms": errors["time_offset_ms"]}


def _true_rig(rig: RigConfig, truth: dict[str, float]) -> RigConfig:
    """The rig the simulator really used (``wrong`` is not mirrored)."""
    keys = ("yaw_deg", "x_m", "y_m", "time_offset_ms")
    return with_radar(rig, **{k: truth[k] for k in keys})


def _beamform(dataset: Path, out: Path) -> tuple[Path, float | None, float | None]:
    """The beamform baseline's store, its AP and positive fraction on its own labels."""
    preds = run_baseline(dataset, 0.5, "beamform", out, "all", overwrite=True)
    result = evaluate(dataset, preds, 0.5, "all")
    return preds, result.ap, result.pos_frac


def _matched_ap(reference: Path, dataset: Path, preds: Path) -> tuple[float | None, int]:
    """AP of ``preds`` (made on ``dataset``) against the labels of ``reference``, on the
    LiDAR scans both paired (matched by the scan's time), and the frames used."""
    ref, ds, store = open_dataset(reference), open_dataset(dataset), open_predictions(preds)
    accumulator = EvalAccumulator.for_grid(store.grid, ref.rig.radar)
    for info in ref.sequences():
        ref_seq, seq = ref.sequence(info.id), ds.sequence(info.id)
        frame_of = {int(t): i for i, t in enumerate(seq.lidar_time_ns)}
        labels, probs = ref_seq.labels("0.5"), store.probs(info.id)
        for i, t in enumerate(ref_seq.lidar_time_ns):
            if int(t) in frame_of:
                accumulator.update(np.asarray(probs[frame_of[int(t)]]), np.asarray(labels[i]))
    return accumulator.result().ap, accumulator.frames


def _row(name: str, seed: int, data: dict[str, Any], truth: dict[str, float]) -> tuple[str, bool]:
    cells, ok = [], True
    for key in ("yaw_deg", "x_m", "y_m", "time_offset_ms"):
        q = data[key]
        if q["estimate"] is None:
            cells.append(f"{key} -- ({q['reason']})")
            ok = ok and key not in BOUNDS
            continue
        error = q["estimate"] - truth[key]
        within = key not in BOUNDS or abs(error) < BOUNDS[key]
        ok = ok and within
        cells.append(f"{key} {error:+.3f} +-{q['uncertainty']:.3f} {q['verdict']}")
    mirrored = data["azimuth_mirrored"]
    ok = ok and mirrored is (name == "mirrored")
    expected = "ok" if name == "clean" else "recalibrate"
    ok = ok and data["verdict"] == expected
    line = (
        f"{name:<9} seed {seed}: {', '.join(cells)}; mirrored {mirrored}; "
        f"verdict {data['verdict']}; {'within bounds' if ok else 'OUT OF BOUNDS'}"
    )
    return line, ok


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--work", type=Path, default=Path("calib-accuracy"))
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS)
    args = parser.parse_args()
    print(f"load average: {os.getloadavg()[0]:.1f}")
    started = time.perf_counter()
    passed = total = 0
    for seed in args.seeds:
        for name in args.scenarios:
            work = args.work / f"{name}-{seed}"
            logs = work / "logs"
            if logs.exists():
                shutil.rmtree(logs)
            options = SCENARIOS[name]
            simulate(logs, sequences=1, seconds=args.seconds, seed=seed, options=options)
            dataset = _dataset(logs, work / "nominal.zarr", logs / "rig.toml")
            report = calibrate(dataset)
            data = report.to_dict()
            line, ok = _row(name, seed, data, _truth(logs))
            print(line, flush=True)
            passed, total = passed + ok, total + 1
            if name != "wrong":
                continue
            fixed_rig = write_rig(
                work / "fixed.toml", calibrated_rig(load_rig(logs / "rig.toml"), report)
            )
            fixed = _dataset(logs, work / "fixed.zarr", fixed_rig)
            true_rig = write_rig(
                work / "true.toml", _true_rig(load_rig(logs / "rig.toml"), _truth(logs))
            )
            reference = _dataset(logs, work / "true.zarr", true_rig)
            again = calibrate(fixed).to_dict()
            before = _beamform(dataset, work / "beamform-nominal.zarr")
            after = _beamform(fixed, work / "beamform-fixed.zarr")
            ap_before, frames = _matched_ap(reference, dataset, before[0])
            ap_after, frames_after = _matched_ap(reference, fixed, after[0])
            ap_true = _beamform(reference, work / "beamform-true.zarr")[1]
            print(
                f"{'':<9} re-ingested with the written rig: beamform AP against the true "
                f"rig's labels {ap_before:.3f} -> {ap_after:.3f} ({frames} -> {frames_after} "
                f"scans; {ap_true:.3f} with the true rig itself); against each dataset's own "
                f"labels {before[1]:.3f} -> {after[1]:.3f} "
                f"(occupied fraction {before[2]:.4f} -> {after[2]:.4f}: other cells); "
                f"labels' agreement with the radar {data['agreement_db']['rig']:.2f} -> "
                f"{again['agreement_db']['rig']:.2f} dB; verdict then {again['verdict']}",
                flush=True,
            )
    print(
        f"{passed} of {total} runs within the bounds; {time.perf_counter() - started:.0f} s "
        f"(load average {os.getloadavg()[0]:.1f})"
    )


if __name__ == "__main__":
    main()
