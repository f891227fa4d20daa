"""`rdbev_data.parallel`: serial, process pool and a real Dask cluster give the same
results in submission order; a worker killed mid-task loses nothing (Dask retries it,
a process pool stops with one clear error); a task Dask gives up on or a lost
scheduler is one clear error; `make_executor` picks the executor and refuses bad
settings with one clear error."""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from support.dask_cluster import DaskCluster
from support.fake_dask import (
    client_closed,
    comm_closed,
    killed_worker,
    scheduler_lost,
    use_fake_client,
)
from support.tasks import digest, fail_on, kill_self, pid_after, write_result

from rdbev_data.errors import ConfigError, RdbevError, WorkerError
from rdbev_data.parallel import (
    DaskExecutor,
    Executor,
    ProcessExecutor,
    SerialExecutor,
    make_executor,
)

# Later tasks finish first, so results in order prove the executor reorders them.
DIGEST_ARGS = [(seed, 50 + seed, 0.05 * (5 - seed)) for seed in range(6)]
EXPECTED = [digest(seed, n) for seed, n, _ in DIGEST_ARGS]


@pytest.fixture
def executors() -> Iterator[list[Executor]]:
    made: list[Executor] = []
    yield made
    for executor in made:
        executor.close()


def test_serial_and_process_pool_agree(executors: list[Executor]) -> None:
    serial, pool = make_executor(1), make_executor(2)
    executors += [serial, pool]
    assert isinstance(serial, SerialExecutor) and serial.name == "serial"
    assert isinstance(pool, ProcessExecutor) and pool.name == "processes(2)"
    assert list(serial.map(digest, DIGEST_ARGS)) == EXPECTED
    assert list(pool.map(digest, DIGEST_ARGS)) == EXPECTED
    assert list(pool.map(digest, [])) == []
    pids = set(pool.map(pid_after, [(0.2,)] * 4))
    assert len(pids) == 2 and os.getpid() not in pids, "expected two spawned worker processes"


@pytest.mark.parametrize("workers", [1, 2])
def test_task_errors_propagate(executors: list[Executor], workers: int) -> None:
    executor = make_executor(workers)
    executors.append(executor)
    results = executor.map(fail_on, [(1, 2), (2, 2), (3, 2)])
    assert next(results) == 10
    with pytest.raises(ValueError, match="task 2 refuses to run"):
        next(results)


@pytest.mark.timeout(120)
def test_dead_pool_worker_is_one_clear_error(executors: list[Executor]) -> None:
    """A worker process killed mid-task (as the OOM killer does) breaks the pool; that
    is a :class:`WorkerError` (one CLI line), not a BrokenProcessPool traceback."""
    pool = make_executor(2)
    executors.append(pool)
    message = (
        r"a worker process of processes\(2\) died mid-task \(likely out of memory or killed\); "
        r"nothing half-written is visible: rerun the same command to finish the job"
    )
    with pytest.raises(WorkerError, match=message) as caught:
        list(pool.map(kill_self, [(1,), (2,)]))
    assert isinstance(caught.value, RdbevError) and isinstance(caught.value, RuntimeError)
    assert caught.value.__cause__ is None and caught.value.__suppress_context__
    # The broken pool refuses new work with the same error, not a traceback.
    with pytest.raises(WorkerError, match=message):
        list(pool.map(digest, DIGEST_ARGS[:1]))


@pytest.mark.parametrize("workers", [0, -1, 1.5, True, "2"])
def test_workers_must_be_a_positive_integer(
    workers: object, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    with pytest.raises(ConfigError, match=rf"--workers {workers!r} must be an integer >= 1"):
        make_executor(workers)  # type: ignore[arg-type]
    # Checked before any scheduler is contacted.
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://127.0.0.1:9")
    with pytest.raises(ConfigError, match="--workers"):
        make_executor(workers)  # type: ignore[arg-type]


def closed_port() -> int:
    """A loopback port nothing listens on (bound, then closed)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
    return port


@pytest.mark.timeout(60)
def test_unreachable_scheduler_is_a_config_error(monkeypatch: pytest.MonkeyPatch) -> None:
    address = f"tcp://127.0.0.1:{closed_port()}"
    with pytest.raises(
        ConfigError, match=rf"cannot reach the Dask scheduler at '{address}': .*refused"
    ):
        make_executor(scheduler=address, connect_timeout_s=0.5)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", address)
    with pytest.raises(
        ConfigError,
        match=rf"cannot reach the Dask scheduler at '{address}'.*DASK_SCHEDULER_ADDRESS",
    ):
        make_executor(connect_timeout_s=0.5)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "")
    assert isinstance(make_executor(), SerialExecutor), "an empty setting means no scheduler"


@pytest.mark.timeout(60)
def test_silent_server_is_not_waited_on_forever() -> None:
    """Something that accepts the connection but never answers (a wrong port) is an
    error after the timeout; a bare Client would wait there forever."""
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(8)
        address = f"tcp://127.0.0.1:{listener.getsockname()[1]}"
        with pytest.raises(
            ConfigError,
            match=rf"cannot reach the Dask scheduler at '{address}': no Dask reply within 0.5 s",
        ):
            make_executor(scheduler=address, connect_timeout_s=0.5)


@pytest.mark.parametrize(
    ("address", "match"),
    [
        ("nonsense", r"--scheduler 'nonsense' is not a Dask scheduler address \(missing port"),
        (
            "http://127.0.0.1:8786",
            r"--scheduler 'http://127\.0\.0\.1:8786' is not a Dask scheduler address \(unknown address scheme",
        ),
    ],
)
def test_malformed_scheduler_address(address: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        make_executor(scheduler=address, connect_timeout_s=0.5)


def test_missing_dask_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(
        ConfigError, match=r"--scheduler 'tcp://h:1' needs the dask extra: pip install"
    ):
        make_executor(scheduler="tcp://h:1")


_STOPPED = (
    r"nothing half-written is visible: check the scheduler, then rerun the same command to "
    "finish the job"
)


@pytest.mark.parametrize(
    ("make_error", "on_submit", "match"),
    [
        (
            killed_worker,
            False,
            r"^digest task 2 of 3 on dask\(tcp://h:1\) was lost with every worker that ran it "
            r"\(likely out of memory or killed\) and Dask's retries are exhausted; nothing "
            r"half-written is visible: rerun the same command to finish the job",
        ),
        (
            scheduler_lost,
            False,
            r"^digest task 2 of 3 on dask\(tcp://h:1\) stopped: the connection to the Dask "
            r"scheduler was lost \(scheduler-connection-lost\); " + _STOPPED,
        ),
        (comm_closed, False, r"^digest task 2 of 3 .* lost \(CommClosedError\); " + _STOPPED),
        (
            client_closed,
            True,
            r"^submitting 3 digest tasks on dask\(tcp://h:1\) stopped: .* lost "
            r"\(ClosedClientError\); " + _STOPPED,
        ),
    ],
)
def test_dask_cluster_gone_is_one_worker_error(
    monkeypatch: pytest.MonkeyPatch, make_error: object, on_submit: bool, match: str
) -> None:
    """What distributed raises when it gives up on a task or loses the scheduler is a
    :class:`WorkerError` (one CLI line), not a traceback (a Client stand-in; the real
    cluster versions are in TestDaskCluster)."""
    pytest.importorskip("distributed")
    client = use_fake_client(monkeypatch, make_error, fail_at=1, on_submit=on_submit)  # type: ignore[arg-type]
    executor = make_executor(scheduler="tcp://h:1")
    results = executor.map(digest, [(seed, 5) for seed in range(3)])
    if not on_submit:
        assert next(results) == digest(0, 5)
    with pytest.raises(WorkerError, match=match) as caught:
        next(results)
    assert caught.value.__cause__ is None and caught.value.__suppress_context__
    client_log = logging.getLogger("distributed.client")
    level = client_log.level
    executor.close()
    assert client.closed == 1 and client_log.level == level


@pytest.mark.slow
@pytest.mark.timeout(240)
class TestDaskCluster:
    def test_same_results_as_serial(
        self, dask_cluster: DaskCluster, executors: list[Executor]
    ) -> None:
        executor = make_executor(scheduler=dask_cluster.address, connect_timeout_s=30)
        executors.append(executor)
        assert (
            isinstance(executor, DaskExecutor) and executor.name == f"dask({dask_cluster.address})"
        )
        assert list(executor.map(digest, DIGEST_ARGS)) == EXPECTED
        assert list(executor.map(digest, DIGEST_ARGS)) == EXPECTED, "a second map of the same tasks"
        pids = set(executor.map(pid_after, [(0.3,)] * 4))
        assert pids == set(dask_cluster.worker_pids), "both workers should have run tasks"

    def test_interleaved_maps_keep_their_own_results(
        self, dask_cluster: DaskCluster, executors: list[Executor]
    ) -> None:
        """Two maps of one function alive at once must not share task keys (the keys
        used to be the function name and position, so the second map got the first
        map's results)."""
        executor = make_executor(scheduler=dask_cluster.address, connect_timeout_s=30)
        executors.append(executor)
        first = executor.map(digest, [(1, 5)])
        second = executor.map(digest, [(2, 5)])
        assert next(first) == digest(1, 5)
        assert next(second) == digest(2, 5)

    def test_scheduler_from_the_environment(
        self, dask_cluster: DaskCluster, executors: list[Executor], monkeypatch: pytest.MonkeyPatch
    ) -> None:
        monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", dask_cluster.address)
        executor = make_executor(4, connect_timeout_s=30)  # the scheduler wins over workers
        executors.append(executor)
        assert executor.name == f"dask({dask_cluster.address})"
        assert list(executor.map(digest, DIGEST_ARGS[:2])) == EXPECTED[:2]
        # An explicit --scheduler wins over the environment.
        monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", f"tcp://127.0.0.1:{closed_port()}")
        executor = make_executor(scheduler=dask_cluster.address, connect_timeout_s=30)
        executors.append(executor)
        assert executor.name == f"dask({dask_cluster.address})"

    def test_worker_address_is_refused(self, dask_cluster: DaskCluster) -> None:
        from distributed import Client

        with Client(dask_cluster.address, timeout="30s", set_as_default=False) as client:
            worker = sorted(client.scheduler_info()["workers"])[0]
        with pytest.raises(
            ConfigError, match=rf"'{worker}' answers as 'Worker', not as a Dask scheduler"
        ):
            make_executor(scheduler=worker, connect_timeout_s=30)

    def test_task_errors_propagate(
        self, dask_cluster: DaskCluster, executors: list[Executor]
    ) -> None:
        executor = make_executor(scheduler=dask_cluster.address, connect_timeout_s=30)
        executors.append(executor)
        results = executor.map(fail_on, [(1, 2), (2, 2)])
        assert next(results) == 10
        with pytest.raises(ValueError, match="task 2 refuses to run"):
            next(results)

    def test_task_dask_gives_up_on_is_one_worker_error(
        self, fragile_dask_cluster: DaskCluster, executors: list[Executor]
    ) -> None:
        executor = make_executor(scheduler=fragile_dask_cluster.address, connect_timeout_s=30)
        executors.append(executor)
        with pytest.raises(
            WorkerError,
            match=r"kill_self task 1 of 1 on dask\(.*\) was lost with every worker that ran "
            r"it \(likely out of memory or killed\) and Dask's retries are exhausted",
        ):
            list(executor.map(kill_self, [(1,)]))

    def test_lost_scheduler_is_one_worker_error(
        self, fresh_dask_cluster: DaskCluster, executors: list[Executor]
    ) -> None:
        cluster = fresh_dask_cluster
        executor = make_executor(scheduler=cluster.address, connect_timeout_s=30)
        executors.append(executor)
        results = executor.map(pid_after, [(0.0,), (5.0,)])
        assert next(results) in cluster.worker_pids
        cluster.scheduler.kill()
        cluster.scheduler.wait(timeout=10)
        with pytest.raises(
            WorkerError,
            match=r"pid_after task 2 of 2 on dask\(.*\) stopped: the connection to the Dask "
            r"scheduler was lost \(scheduler-connection-lost\)",
        ):
            next(results)

    def test_killed_worker_task_is_retried_on_the_other(
        self, fresh_dask_cluster: DaskCluster, executors: list[Executor], tmp_path: Path
    ) -> None:
        cluster = fresh_dask_cluster
        out = tmp_path / "results"
        out.mkdir()
        executor = make_executor(scheduler=cluster.address, connect_timeout_s=30)
        executors.append(executor)
        killed: dict[str, int] = {}

        def kill_first_busy_worker() -> None:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not killed:
                for marker in sorted(out.glob("attempt-*")):
                    task, pid = (int(part) for part in marker.name.split("-")[1:])
                    if pid in cluster.worker_pids:
                        os.kill(pid, signal.SIGKILL)  # mid-task: it sleeps after its marker
                        killed.update(task=task, pid=pid)
                        return
                time.sleep(0.01)

        killer = threading.Thread(target=kill_first_busy_worker, daemon=True)
        killer.start()
        n_tasks = 4
        try:
            results = list(executor.map(write_result, [(str(out), i, 1.0) for i in range(n_tasks)]))
        finally:
            killer.join(timeout=65)
        assert killed, "no task started on a worker within 60 s"
        dead = next(w for w in cluster.workers if w.pid == killed["pid"])
        assert dead.wait(timeout=10) == -signal.SIGKILL
        survivor = next(pid for pid in cluster.worker_pids if pid != killed["pid"])

        assert [r["task"] for r in results] == list(range(n_tasks))
        assert results[killed["task"]]["pid"] == survivor, (
            "the lost task should rerun on the other worker"
        )
        attempts = sorted(p.name for p in out.glob(f"attempt-{killed['task']}-*"))
        assert attempts == sorted(
            [f"attempt-{killed['task']}-{killed['pid']}", f"attempt-{killed['task']}-{survivor}"]
        )
        files = sorted(p.name for p in out.iterdir() if not p.name.startswith("attempt-"))
        assert files == [f"result-{i}.json" for i in range(n_tasks)], (
            "one result per task, no temporary leftovers"
        )
        for i in range(n_tasks):
            record = json.loads((out / f"result-{i}.json").read_text())
            assert record == {"task": i, "pid": results[i]["pid"], "square": i * i}
