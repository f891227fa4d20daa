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
rig ``--write-rig`` wrote, labels them again and compares, before and after: the AP of
the beamform baseline against the labels (``rdbev baselines --method beamform`` then
``rdbev eval --split all``) and the labels' agreement with the radar (the report's
``agreement_db.rig``: mean dB above its range gate's median of the radar power on
LiDAR-occupied cells at the rig's pose).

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

from rdbev_data.calibrate import calibrate, calibrated_rig, write_rig
from rdbev_data.config import load_rig
from rdbev_data.eval import evaluate, run_baseline
from rdbev_data.ingest import IngestOptions, ingest
from rdbev_data.labels import build_labels
from rdbev_data.sim import MountError, SimOptions, simulate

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


def _beamform_ap(dataset: Path, work: Path) -> float | None:
    preds = run_baseline(dataset, 0.5, "beamform", work / "beamform.zarr", "all", overwrite=True)
    return evaluate(dataset, preds, 0.5, "all").ap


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
            again = calibrate(fixed).to_dict()
            before, after = _beamform_ap(dataset, work), _beamform_ap(fixed, work)
            print(
                f"{'':<9} re-ingested with the written rig: beamform AP {before:.3f} -> "
                f"{after:.3f}; labels' agreement with the radar "
                f"{data['agreement_db']['rig']:.2f} -> {again['agreement_db']['rig']:.2f} dB; "
                f"verdict then {again['verdict']}",
                flush=True,
            )
    print(
        f"{passed} of {total} runs within the bounds; {time.perf_counter() - started:.0f} s "
        f"(load average {os.getloadavg()[0]:.1f})"
    )


if __name__ == "__main__":
    main()
