"""Fuzzing at scale: every hardening target for 100,000 generated inputs (default).

The targets are those of the hardening tests (``tests/support/fuzz_targets.py``): SMS transport
and cube assembly, PointCloud2, edgefirst RadarCube, Velodyne packets (in a child
process: velodyne-decoder is C++ and a crash there must not end the run), pcap, pcapng,
MCAP and ROS 1 bag files, rig dicts and rig TOML text.  Each input is a valid seed
damaged by random mutations; anything but an :class:`RdbevError` escaping a decoder
is a failure.  Prints, per target, inputs tried, distinct failures (type and place,
with a count and the first message) and inputs per second.

    python benchmarks/bench_fuzz.py [--inputs 100000] [--targets sms,pointcloud2] [--seed 0]

Optionally, coverage-guided with atheris (libFuzzer) on one byte target, seeded with the
same valid inputs; atheris is not a project dependency, so run it from a separate venv
that also sees the project's (``/tmp/atheris-venv`` here: ``python -m venv``, ``pip install
atheris``, and a ``.pth`` line ``import site; site.addsitedir("<project venv>/site-packages")``)::

    /tmp/atheris-venv/bin/python benchmarks/bench_fuzz.py --atheris pointcloud2 -- -runs=100000

libFuzzer prints its own statistics and stops at the first failure (saving the input).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # the fuzz targets are the tests' (tests/support)

import support.fuzz_targets as ft  # noqa: E402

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
                "-m",
                "support.fuzz_targets",
                target,
                "--inputs",
                str(n),
                "--seed",
                str(seed * 100_003 + chunk),
            ],
            capture_output=True,
            text=True,
            env={**os.environ, "PYTHONPATH": str(REPO / "tests")},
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


_ATHERIS_TARGETS = (
    "pointcloud2",
    "radar_cube",
    "rig_text",
    "file_pcap",
    "file_pcapng",
    "file_mcap",
)


def _instrument_python(atheris: object) -> None:
    """Coverage instrumentation of the project's plain Python functions and methods.

    Not ``atheris.instrument_all()``: it rewrites the bytecode of numba kernels too,
    which numba then fails to compile (TypingError)."""
    import inspect
    import types

    for name, module in list(sys.modules.items()):
        if not name.startswith("rdbev_data") or module is None:
            continue
        for owner in [module, *(v for v in vars(module).values() if inspect.isclass(v))]:
            for attr, value in list(vars(owner).items()):
                if isinstance(value, types.FunctionType) and value.__module__ == name:
                    setattr(owner, attr, atheris.instrument_func(value))  # type: ignore[attr-defined]


def run_atheris(target: str, libfuzzer_args: list[str]) -> None:
    """Coverage-guided fuzzing of one byte target with atheris (does not return)."""
    import atheris  # not a dependency: see the module docstring

    tmp = Path(tempfile.mkdtemp(prefix="rdbev-atheris-"))
    corpus = tmp / "corpus"
    corpus.mkdir()
    if target.startswith("file_"):
        fmt = target[len("file_") :]
        seeds = [ft.log_file_seeds(tmp / "seeds")[fmt]]
        run = lambda data: ft.run_log_file(data, fmt, tmp)  # noqa: E731
    elif target == "rig_text":
        seeds = [ft.rig_text_seed()]
        run = lambda data: ft.run_rig_text(data, tmp)  # noqa: E731
    else:
        seeds = ft.pointcloud2_seeds() if target == "pointcloud2" else ft.radar_cube_seeds()
        run = ft.run_pointcloud2 if target == "pointcloud2" else ft.run_radar_cube
    for k, seed in enumerate(seeds):
        (corpus / f"seed{k}").write_bytes(seed)
    _instrument_python(atheris)
    argv = [sys.argv[0], str(corpus), f"-artifact_prefix={tmp}/", *libfuzzer_args]
    print(f"atheris on {target}: corpus {corpus}, failures saved under {tmp}", flush=True)
    atheris.Setup(argv, run)
    atheris.Fuzz()


def main() -> int:
    if "--atheris" in sys.argv:
        at = sys.argv.index("--atheris")
        target = sys.argv[at + 1]
        if target not in _ATHERIS_TARGETS:
            raise SystemExit(f"--atheris takes one of {_ATHERIS_TARGETS}, got {target!r}")
        rest = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
        run_atheris(target, rest)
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
