"""Fuzzing at scale: every hardening target for 100,000 generated inputs (default).

The targets are those of ``tests/hardening`` (``hardening_fuzz_targets``): SMS transport
and cube assembly, PointCloud2, edgefirst RadarCube, Velodyne packets (in a child
process: velodyne-decoder is C++ and a crash there must not end the run), pcap, pcapng,
MCAP and ROS 1 bag files, rig dicts and rig TOML text.  Each input is a valid seed
damaged by random mutations; anything but an :class:`RdbevError` escaping a decoder
is a failure.  Prints, per target, inputs tried, distinct failures (type and place,
with a count and the first message) and inputs per second.

    python benchmarks/bench_fuzz.py [--inputs 100000] [--targets sms,pointcloud2] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "hardening"))

import hardening_fuzz_targets as ft  # noqa: E402

_CHILD_CHUNK = 5000  # velodyne inputs per child process


def _run_child(target: str, inputs: int, seed: int) -> dict:
    """The target in child processes of ``_CHILD_CHUNK`` inputs; a child killed by a
    signal counts as one failure (and its chunk stops there)."""
    failures: dict[str, dict] = {}
    done = 0
    chunk = 0
    while done < inputs:
        n = min(_CHILD_CHUNK, inputs - done)
        proc = subprocess.run(
            [
                sys.executable,
                str(REPO / "tests" / "hardening" / "hardening_fuzz_targets.py"),
                target,
                "--inputs",
                str(n),
                "--seed",
                str(seed * 100_003 + chunk),
            ],
            capture_output=True,
            text=True,
        )
        if proc.returncode != 0:
            key = f"child exit {proc.returncode} (seed {seed * 100_003 + chunk})"
            failures[key] = {"count": 1, "example": proc.stderr[-300:]}
        else:
            for key, found in json.loads(proc.stdout.strip().splitlines()[-1])["failures"].items():
                have = failures.setdefault(key, {"count": 0, "example": found["example"]})
                have["count"] += found["count"]
        done += n
        chunk += 1
    return {"target": target, "inputs": inputs, "failures": failures}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inputs", type=int, default=100_000, help="inputs per target")
    parser.add_argument("--targets", default="", help="comma-separated (default: all)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", dest="json_path", help="also write the results here")
    args = parser.parse_args()
    results = []
    with tempfile.TemporaryDirectory(prefix="rdbev-bench-fuzz-") as tmp:
        engines = ft.make_engines(Path(tmp))
        names = [t for t in args.targets.split(",") if t] or list(engines)
        unknown = sorted(set(names) - set(engines))
        if unknown:
            parser.error(f"unknown targets {unknown}; known: {sorted(engines)}")
        print(f"{'target':<14} {'inputs':>8} {'failures':>8} {'inputs/s':>9}")
        for name in names:
            start = time.perf_counter()
            if name == "velodyne":
                result = _run_child(name, args.inputs, args.seed)
            else:
                result = ft.fuzz(engines[name], args.inputs, args.seed)
            seconds = time.perf_counter() - start
            result["seconds"] = round(seconds, 1)
            results.append(result)
            distinct = len(result["failures"])
            print(
                f"{name:<14} {result['inputs']:>8} {distinct:>8} "
                f"{result['inputs'] / seconds:>9.0f}",
                flush=True,
            )
            for key, found in result["failures"].items():
                print(f"    {found['count']:>6} x {key}: {found['example']}", flush=True)
    if args.json_path:
        Path(args.json_path).write_text(json.dumps(results, indent=2) + "\n")
    return 1 if any(r["failures"] for r in results) else 0


if __name__ == "__main__":
    raise SystemExit(main())
