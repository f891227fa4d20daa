"""One executor interface for per-sequence work: serial, local processes or Dask.

Stages hand a top-level function and a list of argument tuples to
:func:`make_executor` ``(...).map``; results come back in submission order.  Each task
owns whole sequence groups, so no two tasks write one shard; the caller (the
coordinator) owns the root record, the index and consolidation.

- ``workers=1`` and no scheduler: serial, in this process.
- ``workers=N``: a local process pool (spawned processes, so numba and zarr state is
  never shared through fork).
- ``scheduler="tcp://HOST:PORT"`` or the ``DASK_SCHEDULER_ADDRESS`` setting: a Dask
  distributed cluster (the ``dask`` extra).  A task lost with a killed worker is
  retried by Dask; tasks are written so a retry replaces a half-written temporary
  group and never duplicates a sequence.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from typing import Any, Protocol

from .errors import ConfigError

__all__ = ["DaskExecutor", "Executor", "ProcessExecutor", "SerialExecutor", "make_executor"]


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
        futures = [self._pool.submit(fn, *a) for a in args]
        for fut in futures:
            yield fut.result()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    def __init__(self, address: str, retries: int = 2) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError(
                f"--scheduler {address!r} needs the dask extra: pip install 'rdbev-data[dask]'"
            ) from None
        try:
            self._client = Client(address, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"cannot reach the Dask scheduler at {address!r}: {exc}") from None
        self.retries = retries
        self.name = f"dask({address})"

    def map(self, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]]) -> Iterator[Any]:
        futures = [
            self._client.submit(fn, *a, pure=False, retries=self.retries, key=f"{fn.__name__}-{i}-{os.getpid()}")
            for i, a in enumerate(args)
        ]
        for fut in futures:
            yield fut.result()

    def close(self) -> None:
        self._client.close()


def make_executor(workers: int = 1, scheduler: str | None = None) -> Executor:
    """The executor for ``--workers`` / ``--scheduler`` (or ``DASK_SCHEDULER_ADDRESS``)."""
    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        return DaskExecutor(address)
    if workers < 1:
        raise ConfigError(f"--workers {workers!r} must be >= 1")
    if workers == 1:
        return SerialExecutor()
    return ProcessExecutor(workers)
