"""A real Dask cluster for the executor tests: one ``dask scheduler`` and two
``dask worker`` processes (one thread each, no nanny, so a killed worker stays dead),
all on 127.0.0.1 with ports chosen by the OS (the scheduler writes its address to a
scheduler file).  Each worker runs in a working folder of its own, as on a cluster,
so a task given a path relative to the caller's folder fails there."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from support import child_env

START_TIMEOUT_S = 90.0


@dataclass
class DaskCluster:
    address: str
    scheduler: subprocess.Popen[bytes]
    workers: list[subprocess.Popen[bytes]] = field(default_factory=list)
    worker_cwds: list[Path] = field(default_factory=list)

    @property
    def worker_pids(self) -> list[int]:
        return [w.pid for w in self.workers]


def _spawn(
    args: list[str], log: Path, cwd: Path | None = None, env_extra: dict[str, str] | None = None
) -> subprocess.Popen[bytes]:
    env = child_env(**(env_extra or {}))  # the workers import support.tasks
    env.pop("DASK_SCHEDULER_ADDRESS", None)
    with log.open("wb") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "dask", *args],
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            cwd=cwd,
            start_new_session=True,  # no terminal signals; we end them ourselves
        )


def _logs(folder: Path) -> str:
    return "\n".join(
        f"--- {p.name}\n{p.read_text(errors='replace')[-2000:]}"
        for p in sorted(folder.glob("*.log"))
    )


def stop_cluster(cluster: DaskCluster) -> None:
    """Workers first: a worker told to stop while its scheduler is going away waits
    for it to come back before giving up."""
    stop_processes(cluster.workers)
    stop_processes([cluster.scheduler])


def stop_processes(procs: list[subprocess.Popen[bytes]]) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
    for proc in procs:
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=15)


def start_cluster(
    folder: Path, n_workers: int = 2, *, allowed_failures: int | None = None
) -> DaskCluster:
    """The cluster; ``allowed_failures``: how many worker deaths a task survives before
    the scheduler gives up on it (KilledWorker; Dask's default is 3)."""
    from distributed import Client

    folder.mkdir(parents=True, exist_ok=True)
    info = folder / "scheduler.json"
    scheduler = _spawn(
        [
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--no-dashboard",
            "--scheduler-file",
            str(info),
            "--idle-timeout",
            "600",
        ],
        folder / "scheduler.log",
        env_extra=(
            None
            if allowed_failures is None
            else {"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": str(allowed_failures)}
        ),
    )
    cluster = DaskCluster(address="", scheduler=scheduler)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not info.is_file() or not info.read_text():
            if scheduler.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the Dask scheduler did not start\n{_logs(folder)}")
            time.sleep(0.1)
        time.sleep(0.1)  # the file is written in one go; let it land
        cluster.address = json.loads(info.read_text())["address"]
        for i in range(n_workers):
            cwd = folder / f"cwd-w{i}"
            cwd.mkdir()
            cluster.worker_cwds.append(cwd)
            cluster.workers.append(
                _spawn(
                    [
                        "worker",
                        cluster.address,
                        "--nthreads",
                        "1",
                        "--nworkers",
                        "1",
                        "--no-nanny",
                        "--no-dashboard",
                        "--name",
                        f"w{i}",
                        "--local-directory",
                        str(folder / f"w{i}"),
                        "--death-timeout",
                        "60",
                    ],
                    folder / f"worker-{i}.log",
                    cwd,
                )
            )
        with Client(cluster.address, timeout="30s", set_as_default=False) as client:
            try:
                client.wait_for_workers(n_workers, timeout=START_TIMEOUT_S)
            except TimeoutError:
                raise RuntimeError(f"the Dask workers did not connect\n{_logs(folder)}") from None
    except BaseException:
        stop_processes([*cluster.workers, scheduler])
        raise
    return cluster
