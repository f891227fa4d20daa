"""One executor interface for per-sequence work: serial, local processes or Dask.

Stages hand a top-level function and a list of argument tuples to
:func:`make_executor` ``(...).map``; results come back in submission order.  Each task
owns whole sequence groups, so no two tasks write one shard; the caller (the
coordinator) owns the root record, the index and consolidation.

- ``workers=1`` and no scheduler: serial, in this process.
- ``workers=N``: a local process pool (spawned processes, so numba and zarr state is
  never shared through fork).  A worker process that dies (killed, out of memory)
  breaks the pool: the run stops with a :class:`WorkerError`; tasks write under
  temporary names, so nothing half-written is visible and a rerun finishes the job.
- ``scheduler="tcp://HOST:PORT"`` or the ``DASK_SCHEDULER_ADDRESS`` setting: a Dask
  distributed cluster (the ``dask`` extra).  A task lost with a killed worker is
  retried by Dask; tasks are written so a retry replaces a half-written temporary
  group and never duplicates a sequence.  A task Dask gives up on (every worker that
  ran it died) or a lost scheduler connection stops the run with a
  :class:`WorkerError`.  The address is checked first (within
  ``connect_timeout_s``): a malformed one, nothing listening, no Dask reply or a
  worker's address instead of the scheduler's is a :class:`ConfigError` naming it.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import os
import socket
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import Any, Protocol, TypeVar

from .errors import ConfigError, WorkerError

__all__ = [
    "DaskExecutor",
    "Executor",
    "ProcessExecutor",
    "SerialExecutor",
    "make_executor",
    "map_sequences",
]

R = TypeVar("R")

_TCP_SCHEMES = ("tcp", "tls", "ws", "wss")


class Executor(Protocol):
    name: str

    def map(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> Iterator[Any]:
        """Run ``fn(*a)`` for each ``a``; yield results in order."""
        ...

    def close(self) -> None: ...


class SerialExecutor:
    name = "serial"

    def map(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> Iterator[Any]:
        for a in args:
            yield fn(*a)

    def close(self) -> None:
        return None


class ProcessExecutor:
    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.name = f"processes({workers})"
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"))

    def map(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> Iterator[Any]:
        try:
            futures = [self._pool.submit(fn, *a) for a in args]
            for fut in futures:
                yield fut.result()
        except BrokenProcessPool:
            # The pool ends every worker once one dies, so no task of this run goes on.
            raise WorkerError(
                f"a worker process of {self.name} died mid-task (likely out of memory or "
                "killed); nothing half-written is visible: rerun the same command to finish "
                "the job, with fewer --workers if memory is short"
            ) from None

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    def __init__(self, address: str, retries: int = 2, *, connect_timeout_s: float = 10.0) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError(
                f"--scheduler {address!r} needs the dask extra: pip install 'rdbev-data[dask]'"
            ) from None
        # Address and reachability are checked before a Client exists: a Client whose
        # construction fails is left half-built, and its finaliser, run later by the
        # garbage collector in whatever thread, can deadlock the next Client's start.
        _probe_scheduler(address, connect_timeout_s)
        try:
            self._client = Client(address, timeout=f"{connect_timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            gc.collect()  # finalise the half-built Client now, in this thread
            raise ConfigError(
                f"cannot connect to the Dask scheduler at {address!r}: {exc}; check that "
                "it is a Dask scheduler (dask scheduler) and --scheduler / DASK_SCHEDULER_ADDRESS"
            ) from None
        self.retries = retries
        self.name = f"dask({address})"
        self._connection_lost = False

    def map(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> Iterator[Any]:
        from distributed import KilledWorker
        from distributed.client import ClosedClientError, FutureCancelledError
        from distributed.comm import CommClosedError

        # Keys unique per call: Client.submit hands back the existing future for a key
        # it already holds, so keys repeated across calls (say, fn name and position)
        # would give a second map the first map's results.
        token = uuid.uuid4().hex
        task = f"submitting {len(args)} {fn.__name__} tasks"
        try:
            futures = [
                self._client.submit(
                    fn, *a, pure=False, retries=self.retries, key=f"{fn.__name__}-{token}-{i}"
                )
                for i, a in enumerate(args)
            ]
            for i, fut in enumerate(futures):
                task = f"{fn.__name__} task {i + 1} of {len(args)}"
                yield fut.result()
        except KilledWorker:
            # Dask gives up on a task once every worker that ran it died.
            raise WorkerError(
                f"{task} on {self.name} was lost with every worker that ran it (likely out "
                "of memory or killed) and Dask's retries are exhausted; nothing half-written "
                "is visible: rerun the same command to finish the job, with more memory per "
                "worker if it is short"
            ) from None
        except (FutureCancelledError, ClosedClientError, CommClosedError) as exc:
            self._connection_lost = True
            reason = getattr(exc, "reason", None) or type(exc).__name__
            raise WorkerError(
                f"{task} on {self.name} stopped: the connection to the Dask scheduler was "
                f"lost ({reason}); nothing half-written is visible: check the scheduler, "
                "then rerun the same command to finish the job"
            ) from None

    def close(self) -> None:
        if not self._connection_lost:
            self._client.close()
            return
        # The client still tries to reconnect; closing cancels that, which distributed
        # logs as an error with a traceback after the run's one error line.
        client_log = logging.getLogger("distributed.client")
        level = client_log.level
        client_log.setLevel(logging.CRITICAL)
        try:
            self._client.close()
        finally:
            client_log.setLevel(level)


def _probe_scheduler(address: str, timeout_s: float) -> None:
    """:class:`ConfigError` unless ``address`` parses and a Dask scheduler answers there
    within ``timeout_s`` (a Client alone waits forever on a server that accepts the
    connection but never replies, such as a wrong port)."""
    from distributed.comm import get_address_host_port, parse_address
    from distributed.comm.registry import backends

    try:
        scheme, _ = parse_address(address)
        if scheme not in backends:
            raise ValueError(f"unknown address scheme {scheme!r}")
        host_port = get_address_host_port(address) if scheme in _TCP_SCHEMES else None
    except (ValueError, TypeError) as exc:
        raise ConfigError(
            f"--scheduler {address!r} is not a Dask scheduler address ({exc}); give it as tcp://HOST:PORT"
        ) from None
    unreachable = (
        f"cannot reach the Dask scheduler at {address!r}: {{}}; start it (dask scheduler) "
        "or check --scheduler / DASK_SCHEDULER_ADDRESS"
    )
    try:
        if host_port is not None:  # fails at once where nothing listens
            socket.create_connection(host_port, timeout=timeout_s).close()
        with ThreadPoolExecutor(1) as pool:  # its own event loop, even if the caller runs one
            reply = pool.submit(asyncio.run, _identity(address, timeout_s)).result()
    except TimeoutError:
        raise ConfigError(unreachable.format(f"no Dask reply within {timeout_s} s")) from None
    except OSError as exc:
        raise ConfigError(unreachable.format(exc)) from None
    kind = reply.get("type") if isinstance(reply, dict) else None
    if kind != "Scheduler":
        raise ConfigError(
            f"{address!r} answers as {kind!r}, not as a Dask scheduler; give the scheduler's address"
        )


async def _identity(address: str, timeout_s: float) -> Any:
    from distributed.comm import connect

    async def ask() -> Any:
        comm = await connect(address, timeout=timeout_s)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    return await asyncio.wait_for(ask(), timeout_s)


def make_executor(
    workers: int = 1, scheduler: str | None = None, *, connect_timeout_s: float = 10.0
) -> Executor:
    """The executor for ``--workers`` / ``--scheduler`` (or ``DASK_SCHEDULER_ADDRESS``).

    ``connect_timeout_s`` bounds the wait for a Dask scheduler; an unreachable or
    malformed address is a :class:`ConfigError` naming it.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"--workers {workers!r} must be an integer >= 1")
    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        return DaskExecutor(address, connect_timeout_s=connect_timeout_s)
    if workers == 1:
        return SerialExecutor()
    return ProcessExecutor(workers)


def map_sequences(
    fn: Callable[..., R],
    tasks: Sequence[tuple[Any, ...]],
    workers: int,
    scheduler: str | None,
    progress: Callable[[str, int, int], None] | None,
    frames: Callable[[R], int],
) -> list[R]:
    """``fn(*task)`` for each task, in order, on :func:`make_executor` ``(min(workers,
    len(tasks)), scheduler)``; a task's second element is its sequence id.

    Serially each call reports its own frames (``fn(*task, progress=progress)``); on
    processes or Dask a task's frames are reported when its result arrives
    (``progress(seq_id, frames(result), frames(result))``)."""
    if not tasks:
        return []
    executor = make_executor(min(workers, len(tasks)), scheduler)
    try:
        if executor.name == "serial":
            return [fn(*task, progress=progress) for task in tasks]
        results: list[R] = []
        for task, result in zip(tasks, executor.map(fn, tasks), strict=True):
            results.append(result)
            if progress is not None:
                progress(task[1], frames(result), frames(result))
        return results
    finally:
        executor.close()
