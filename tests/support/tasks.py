"""Top-level task functions for the executor tests (importable by spawned processes
and by the Dask workers, which get this folder on PYTHONPATH)."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np


def digest(seed: int, n: int, delay_s: float = 0.0) -> dict[str, Any]:
    """A deterministic result of ``seed`` and ``n``; ``delay_s`` scrambles completion order."""
    time.sleep(delay_s)
    values = np.random.default_rng(seed).integers(0, 1000, n)
    return {"seed": seed, "n": n, "sum": int(values.sum()), "head": values[:3].tolist()}


def pid_after(delay_s: float) -> int:
    """The process id of the worker, after ``delay_s`` (so tasks spread over workers)."""
    time.sleep(delay_s)
    return os.getpid()


def fail_on(value: int, bad: int) -> int:
    if value == bad:
        raise ValueError(f"task {value!r} refuses to run")
    return value * 10


def write_result(out_dir: str, task: int, delay_s: float) -> dict[str, int]:
    """Write ``result-<task>.json`` the way a stage writes a sequence: into a temporary
    file first (left half-written if the worker dies), then ``os.replace``; a retry
    overwrites the same temporary name, so nothing is left behind or duplicated.
    ``attempt-<task>-<pid>`` records each attempt and the process that made it."""
    out = Path(out_dir)
    pid = os.getpid()
    (out / f"attempt-{task}-{pid}").touch()
    tmp = out / f".tmp-result-{task}.json"
    tmp.write_text('{"task": ', "utf-8")
    time.sleep(delay_s)
    tmp.write_text(json.dumps({"task": task, "pid": pid, "square": task * task}), "utf-8")
    os.replace(tmp, out / f"result-{task}.json")
    return {"task": task, "pid": pid}


def kill_self(value: int) -> int:
    """Die the way an out-of-memory kill ends a worker: SIGKILL, no cleanup."""
    os.kill(os.getpid(), signal.SIGKILL)
    return value
