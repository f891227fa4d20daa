"""A stand-in for ``distributed.Client`` whose futures fail the way a cluster that went
away makes them fail, so :class:`~rdbev_data.parallel.DaskExecutor` can be tested
without starting one (real-cluster versions are in test_parallel_executors.py)."""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import pytest


def killed_worker(key: str) -> BaseException:
    """What ``Future.result()`` raises once every worker that ran ``key`` died."""
    from distributed import KilledWorker

    return KilledWorker(key, SimpleNamespace(address="tcp://10.0.0.7:40001"), 3)


def scheduler_lost(key: str) -> BaseException:
    """What ``Future.result()`` raises once the client lost its scheduler."""
    from distributed.client import FutureCancelledError

    return FutureCancelledError(key, "scheduler-connection-lost", "Client lost the connection")


def comm_closed(key: str) -> BaseException:
    from distributed.comm import CommClosedError

    return CommClosedError(
        f"in <TCP (closed) ConnectionPool.gather local=tcp://127.0.0.1:1>: {key}"
    )


def client_closed(key: str) -> BaseException:
    from distributed.client import ClosedClientError

    return ClosedClientError("Client is closed. Can't send update-graph message.")


class FakeFuture:
    def __init__(self, key: str, error: BaseException | None, value: Any) -> None:
        self.key = key
        self._error = error
        self._value = value

    def result(self) -> Any:
        if self._error is not None:
            raise self._error
        return self._value


class FakeClient:
    """Runs tasks at once; task ``fail_at`` (0-based) fails with ``make_error(key)``,
    raised by ``result()`` or, with ``on_submit``, by ``submit()`` itself."""

    fail_at = 0
    make_error: Callable[[str], BaseException] = staticmethod(killed_worker)
    on_submit = False
    closed = 0

    def __init__(self, address: str, **kwargs: Any) -> None:
        self.address = address
        self._submitted = 0

    def submit(self, fn: Callable[..., Any], *args: Any, key: str, **kwargs: Any) -> FakeFuture:
        index = self._submitted
        self._submitted += 1
        if index != self.fail_at:
            return FakeFuture(key, None, fn(*args))
        error = type(self).make_error(key)
        if self.on_submit:
            raise error
        return FakeFuture(key, error, None)

    def close(self) -> None:
        type(self).closed += 1


def use_fake_client(
    monkeypatch: pytest.MonkeyPatch,
    make_error: Callable[[str], BaseException],
    *,
    fail_at: int = 0,
    on_submit: bool = False,
) -> type[FakeClient]:
    """Make ``DaskExecutor`` connect to a :class:`FakeClient` (any address is accepted)."""
    import distributed

    import rdbev_data.parallel

    fake = type(
        "Client",
        (FakeClient,),
        {
            "make_error": staticmethod(make_error),
            "fail_at": fail_at,
            "on_submit": on_submit,
            "closed": 0,
        },
    )
    monkeypatch.setattr(distributed, "Client", fake)
    monkeypatch.setattr(rdbev_data.parallel, "_probe_scheduler", lambda address, timeout_s: None)
    return fake
