"""The retry policy of remote reads (store/_retry.py): waits, options, which failures
are retried; the servers that produce them are in test_store_faults.py."""

from __future__ import annotations

import asyncio
import errno
import pickle
from datetime import UTC, datetime, timedelta
from email.utils import format_datetime
from types import SimpleNamespace

import aiohttp
import pytest
from multidict import CIMultiDict, CIMultiDictProxy

from rdbev_data.errors import DatasetError
from rdbev_data.store import RemoteReadError, RetryPolicy, open_dataset
from rdbev_data.store._retry import (
    ShortBodyError,
    backend_options,
    classify,
    describe_key,
    retrying,
    split_retry_options,
)

FAST = RetryPolicy(retries=3, backoff_s=0.001, backoff_max_s=0.002)


def test_waits_double_up_to_the_cap_with_jitter() -> None:
    policy = RetryPolicy(backoff_s=1.0, backoff_max_s=20.0)
    low = [policy.wait_s(k, draw=0.0) for k in range(policy.retries)]
    high = [policy.wait_s(k, draw=1.0) for k in range(policy.retries)]
    assert high == [1, 2, 4, 8, 16, 20, 20, 20, 20, 20]
    assert low == [h / 2 for h in high]
    # The README's "65.5 to 131 s of waiting" for the defaults:
    defaults = RetryPolicy()
    assert defaults.tries == 11
    assert sum(defaults.wait_s(k, draw=0.0) for k in range(defaults.retries)) == 65.5
    assert sum(defaults.wait_s(k, draw=1.0) for k in range(defaults.retries)) == 131
    assert all(0.5 <= policy.wait_s(2) / 4 <= 1.0 for _ in range(100))
    assert policy.wait_s(1000, draw=1.0) == 20  # no overflow far out


def test_retry_after_is_honoured_up_to_the_cap() -> None:
    policy = RetryPolicy(backoff_s=1.0, backoff_max_s=20.0)
    assert policy.wait_s(0, retry_after_s=7.0, draw=0.0) == 7.0
    assert policy.wait_s(0, retry_after_s=3600.0, draw=0.0) == 20.0
    assert policy.wait_s(4, retry_after_s=1.0, draw=1.0) == 16.0  # the backoff is longer


def response_error(status: int, message: str, **headers: str) -> aiohttp.ClientResponseError:
    return aiohttp.ClientResponseError(
        None,  # type: ignore[arg-type]
        (),
        status=status,
        message=message,
        headers=CIMultiDictProxy(CIMultiDict(headers)),
    )


def test_http_failures_that_are_retried() -> None:
    soon = format_datetime(datetime.now(UTC) + timedelta(seconds=30), usegmt=True)
    cases = {
        response_error(503, "Service Unavailable"): ("HTTP 503 Service Unavailable", None),
        response_error(500, "Internal Server Error"): ("HTTP 500 Internal Server Error", None),
        response_error(429, "Too Many Requests", **{"Retry-After": "4"}): (
            "HTTP 429 Too Many Requests",
            4.0,
        ),
        response_error(408, "Request Timeout"): ("HTTP 408 Request Timeout", None),
        aiohttp.ServerDisconnectedError(): ("connection failed (Server disconnected)", None),
        aiohttp.ClientPayloadError("Response payload is not completed"): (
            "body cut short (Response payload is not completed)",
            None,
        ),
        ConnectionResetError(errno.ECONNRESET, "Connection reset by peer"): (
            "connection failed ([Errno 104] Connection reset by peer)",
            None,
        ),
        ShortBodyError("short body: 5 of 10 bytes"): (
            "short body: 5 of 10 bytes (cut in transit, or the file on the server is truncated)",
            None,
        ),
    }
    for exc, (reason, retry_after) in cases.items():
        failure = classify(exc)
        assert failure is not None and failure.transient, exc
        assert (failure.reason, failure.retry_after_s) == (reason, retry_after)
    failure = classify(TimeoutError(), FAST)
    assert failure is not None and failure.reason == "no answer in 30 s (timeout)"
    dated = classify(response_error(503, "Service Unavailable", **{"Retry-After": soon}))
    assert dated is not None and dated.retry_after_s is not None
    assert 25 < dated.retry_after_s <= 30


def test_failures_that_are_not_retried() -> None:
    forbidden = classify(response_error(403, "Forbidden"))
    assert forbidden is not None and not forbidden.transient
    assert forbidden.reason == "HTTP 403 Forbidden"
    if hasattr(aiohttp, "ClientConnectorDNSError"):
        key = SimpleNamespace(host="nosuch.invalid", port=80, ssl=True)  # a ConnectionKey
        dns = classify(
            aiohttp.ClientConnectorDNSError(key, OSError(-2, "Name or service not known"))
        )
        assert dns is not None and not dns.transient and dns.reason.startswith("host not found")
    for exc in (FileNotFoundError("x"), PermissionError("denied"), TypeError("bad option")):
        assert classify(exc) is None  # the caller says what to do


def test_s3_errors_wrapped_by_s3fs() -> None:
    botocore = pytest.importorskip("botocore.exceptions")

    def wrapped(status: int, code: str, **headers: str) -> OSError:
        meta = {"HTTPStatusCode": status, "HTTPHeaders": headers}
        error = botocore.ClientError(
            {"Error": {"Code": code}, "ResponseMetadata": meta}, "GetObject"
        )
        out = OSError(errno.EBUSY, str(error))
        out.__cause__ = error  # what s3fs' translate_boto_error does
        return out

    slow = classify(wrapped(503, "SlowDown", **{"retry-after": "2"}))
    assert slow is not None and slow.transient and slow.reason == "HTTP 503 SlowDown"
    assert slow.retry_after_s == 2.0
    head = classify(wrapped(503, "503"))
    assert head is not None and head.reason == "HTTP 503"
    timeout = classify(wrapped(400, "RequestTimeout"))
    assert timeout is not None and timeout.transient
    assert classify(wrapped(403, "AccessDenied")) is None
    closed = classify(botocore.ConnectionClosedError(endpoint_url="http://127.0.0.1:1/x"))
    assert closed is not None and closed.transient and closed.reason.startswith("connection failed")
    read = classify(botocore.ReadTimeoutError(endpoint_url="http://127.0.0.1:1/x"))
    assert read is not None and read.transient and read.reason.startswith("no answer")


def test_retrying_tries_then_names_the_url() -> None:
    calls: list[int] = []

    async def flaky() -> str:
        calls.append(1)
        if len(calls) < 3:
            raise aiohttp.ServerDisconnectedError()
        return "data"

    assert asyncio.run(retrying(flaky, FAST, "http://h/x", "the frame index")) == "data"
    assert len(calls) == 3

    async def down() -> str:
        calls.append(1)
        raise response_error(503, "Service Unavailable")

    calls.clear()
    with pytest.raises(RemoteReadError) as caught:
        asyncio.run(retrying(down, FAST, "http://h/x", "the frame index"))
    assert len(calls) == 4
    message = str(caught.value)
    assert message.startswith(
        "cannot read the frame index at http://h/x: HTTP 503 Service Unavailable, on all 4 "
        "tries in "
    )
    assert message.endswith(
        "; the server or the network keeps failing: rerun later, or retry for longer with "
        "--storage-option retries=N (now 3) or timeout=SECONDS"
    )
    assert caught.value.url == "http://h/x" and caught.value.reason.startswith("HTTP 503")
    # no chain: aiohttp's errors (their header maps) do not pickle, and Dask pickles
    # an error's whole chain (tblib) to send it from a worker
    assert caught.value.__cause__ is None and caught.value.__context__ is None
    copy = pickle.loads(pickle.dumps(caught.value))  # crosses process pools intact
    assert (str(copy), copy.url, copy.reason) == (message, caught.value.url, caught.value.reason)

    async def forbidden() -> str:
        calls.append(1)
        raise response_error(403, "Forbidden")

    calls.clear()
    with pytest.raises(RemoteReadError, match="HTTP 403 Forbidden; not retried: check the URL"):
        asyncio.run(retrying(forbidden, FAST, "http://h/x", "the frame index"))
    assert len(calls) == 1

    async def missing() -> str:
        raise FileNotFoundError("http://h/x")

    with pytest.raises(FileNotFoundError):
        asyncio.run(retrying(missing, FAST, "http://h/x", "the frame index"))


def test_options_set_the_policy_and_the_rest_pass_on() -> None:
    policy, rest = split_retry_options(
        {"retries": 2, "timeout": 5, "retry_backoff": 0.5, "retry_backoff_max": 3, "anon": True}
    )
    assert policy == RetryPolicy(retries=2, timeout_s=5.0, backoff_s=0.5, backoff_max_s=3.0)
    assert rest == {"anon": True}
    assert split_retry_options({}) == (RetryPolicy(), {})
    for options, match in (
        ({"retries": True}, "retries=True is not a whole number 0..100"),
        ({"retries": 101}, "retries=101 is not a whole number"),
        ({"retries": 1.5}, "retries=1.5 is not a whole number"),
        ({"timeout": -1}, "timeout=-1 is not a number of seconds more than 0, e.g. timeout=30"),
        ({"retry_backoff_max": "x"}, "retry_backoff_max='x' is not a number of seconds 0 or more"),
    ):
        with pytest.raises(DatasetError, match=match):
            split_retry_options(options)
    with pytest.raises(DatasetError, match="storage option retries=-2"):
        open_dataset("http://127.0.0.1:9/ds.zarr", {"retries": -2})  # before any request


def test_backend_options_set_timeouts_and_turn_s3_retries_off() -> None:
    policy = RetryPolicy(timeout_s=7.0)
    http = backend_options("https", policy, {"headers": {"a": "b"}})
    timeout = http["client_kwargs"]["timeout"]
    assert (timeout.total, timeout.sock_connect, timeout.sock_read) == (None, 7.0, 7.0)
    assert http["headers"] == {"a": "b"}
    mine = aiohttp.ClientTimeout(total=1)
    assert backend_options("http", policy, {"client_kwargs": {"timeout": mine}}) == {
        "client_kwargs": {"timeout": mine}
    }
    s3 = backend_options("s3", policy, {"anon": True})
    assert s3 == {
        "anon": True,
        "config_kwargs": {
            "retries": {"total_max_attempts": 1},
            "connect_timeout": 7.0,
            "read_timeout": 7.0,
        },
    }
    given = backend_options("s3", policy, {"config_kwargs": {"read_timeout": 99}})
    assert given["config_kwargs"]["read_timeout"] == 99
    assert backend_options("gs", policy, {"token": "anon"}) == {"token": "anon"}


def test_keys_are_described_for_messages() -> None:
    assert describe_key("zarr.json") == "the root metadata"
    assert describe_key("index.parquet") == "the frame index"
    assert describe_key("sequences/drive-0003/radar/cube/c/4/0/0/0/0/0") == (
        "sequence 'drive-0003', radar/cube"
    )
    assert describe_key("sequences/drive-0003/labels/0.5/state/c/0/0/0") == (
        "sequence 'drive-0003', labels/0.5/state"
    )
    assert describe_key("sequences/drive-0003/prob/zarr.json") == "sequence 'drive-0003', prob"
    assert describe_key("other/key") == "other/key"


def test_the_cli_help_gives_the_policy_defaults() -> None:
    from click.testing import CliRunner
    from rdbev_cli.main import cli

    result = CliRunner().invoke(cli, ["info", "--help"])
    assert result.exit_code == 0, result.output
    defaults = RetryPolicy()
    want = (
        f"(defaults {defaults.retries}, {defaults.timeout_s:g}, {defaults.backoff_s:g}, "
        f"{defaults.backoff_max_s:g})"
    )
    assert want in " ".join(result.output.split()), result.output
