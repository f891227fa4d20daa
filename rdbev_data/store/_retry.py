"""Retries of remote reads: one :class:`RetryPolicy` for every request a remote dataset
or predictions store costs (metadata, ``index.parquet``, shards and their byte ranges),
in every process that reads it (DataLoader workers included).

Retried: HTTP 5xx, 429 and 408 (waiting at least as long as ``Retry-After`` asks, up to
the backoff cap), S3's SlowDown / ServiceUnavailable / InternalError / RequestTimeout,
refused, reset or closed connections, timeouts, bodies cut short (fewer bytes than their
Content-Length) and byte ranges answered with fewer bytes than asked for.  Waits grow
exponentially from ``retry_backoff`` seconds, capped at ``retry_backoff_max``, each
drawn between half and all of its step so that many readers do not retry in step.
Not retried: other HTTP statuses (403, 404, 416, ...), host names that do not resolve,
TLS errors, access and credential errors, bad storage options.  A read that still fails is a :class:`RemoteReadError` naming the
URL, what it held, the last failure and the number of tries.

The policy comes from storage options, which this module takes out before the rest go
to fsspec (:func:`split_retry_options`); :func:`backend_options` sets the back-end's
timeouts from it and turns botocore's retries off, :func:`single_try_backend` s3fs's, so
that a failing request is tried ``retries + 1`` times in all rather than the product of
three retry loops (and ours alone honours Retry-After and counts the tries it reports).
"""

from __future__ import annotations

import asyncio
import logging
import random
import time
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass
from email.utils import parsedate_to_datetime
from typing import Any, NamedTuple, TypeVar

from ..errors import DatasetError

__all__ = [
    "RETRY_OPTIONS",
    "Failure",
    "RemoteReadError",
    "RetryPolicy",
    "ShortBodyError",
    "backend_options",
    "classify",
    "describe_key",
    "retrying",
    "single_try_backend",
    "split_retry_options",
]

log = logging.getLogger("rdbev_data.store")

T = TypeVar("T")

_MAX_RETRIES = 100
_TRANSIENT_STATUS = frozenset({408, 429})
_TRANSIENT_S3_CODES = frozenset(
    {
        "InternalError",
        "RequestTimeout",
        "ServiceUnavailable",
        "SlowDown",
        "Throttling",
        "ThrottlingException",
        "TooManyRequests",
        "TooManyRequestsException",
    }
)
_CHAIN_DEPTH = 5


@dataclass(frozen=True)
class RetryPolicy:
    """How remote reads are retried.

    ``retries``: retries after the first try (0 = try once); ``timeout_s``: seconds to
    connect and between received bytes before a try counts as failed; ``backoff_s``: the
    first wait, doubled for each further retry up to ``backoff_max_s``.

    The defaults wait 65 to 131 s in all before a read that keeps failing is given up
    (steps 1, 2, 4, 8, 16, then 20 s, each times 0.5 to 1): they ride out a bad minute.
    """

    retries: int = 10
    timeout_s: float = 30.0
    backoff_s: float = 1.0
    backoff_max_s: float = 20.0

    @property
    def tries(self) -> int:
        return self.retries + 1

    def wait_s(
        self, retry: int, retry_after_s: float | None = None, draw: float | None = None
    ) -> float:
        """Seconds to wait before retry ``retry`` (0 for the first): the capped step times
        a jitter factor in [0.5, 1] (``0.5 + draw / 2``, ``draw`` uniform in [0, 1)),
        and at least ``retry_after_s`` (the server's Retry-After) up to the cap."""
        step = min(self.backoff_max_s, self.backoff_s * 2.0 ** min(retry, 64))
        wait = step * (0.5 + 0.5 * (random.random() if draw is None else draw))
        if retry_after_s is not None:
            wait = max(wait, min(retry_after_s, self.backoff_max_s))
        return wait


RETRY_OPTIONS = {
    "retries": "retries after the first try",
    "timeout": "seconds",
    "retry_backoff": "seconds",
    "retry_backoff_max": "seconds",
}


def split_retry_options(options: Mapping[str, Any]) -> tuple[RetryPolicy, dict[str, Any]]:
    """(the retry policy, the other options) of storage ``options``.

    ``retries`` (int 0..100), ``timeout`` (s > 0), ``retry_backoff`` and
    ``retry_backoff_max`` (s >= 0) set the policy; a bad value is a DatasetError.
    """
    defaults = RetryPolicy()
    retries = options.get("retries", defaults.retries)
    if (
        isinstance(retries, bool)
        or not isinstance(retries, int)
        or not 0 <= retries <= _MAX_RETRIES
    ):
        raise DatasetError(
            f"storage option retries={retries!r} is not a whole number 0..{_MAX_RETRIES}, "
            "e.g. retries=10"
        )
    policy = RetryPolicy(
        retries=retries,
        timeout_s=_seconds(options, "timeout", defaults.timeout_s, positive=True),
        backoff_s=_seconds(options, "retry_backoff", defaults.backoff_s),
        backoff_max_s=_seconds(options, "retry_backoff_max", defaults.backoff_max_s),
    )
    return policy, {k: v for k, v in options.items() if k not in RETRY_OPTIONS}


def _seconds(options: Mapping[str, Any], key: str, default: float, positive: bool = False) -> float:
    value = options.get(key, default)
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not (value > 0 if positive else value >= 0)
        or value == float("inf")
    ):
        bound = "more than 0" if positive else "0 or more"
        raise DatasetError(
            f"storage option {key}={value!r} is not a number of seconds {bound}, "
            f"e.g. {key}={default:g}"
        )
    return float(value)


def backend_options(protocol: str, policy: RetryPolicy, options: dict[str, Any]) -> dict[str, Any]:
    """fsspec storage options for ``protocol`` with the policy's timeouts, and the
    back-end's own retries off where it has them (s3fs, botocore).  Options the user
    gave for the back-end (``client_kwargs``, ``config_kwargs``) win."""
    out = dict(options)
    if protocol in ("http", "https"):
        import aiohttp

        client = dict(out.get("client_kwargs") or {})
        client.setdefault(
            "timeout",
            aiohttp.ClientTimeout(
                total=None, sock_connect=policy.timeout_s, sock_read=policy.timeout_s
            ),
        )
        out["client_kwargs"] = client
    elif protocol in ("s3", "s3a"):
        config = dict(out.get("config_kwargs") or {})
        config.setdefault("retries", {"total_max_attempts": 1})
        config.setdefault("connect_timeout", policy.timeout_s)
        config.setdefault("read_timeout", policy.timeout_s)
        out["config_kwargs"] = config
    return out


def single_try_backend(fs: Any) -> None:
    """Turn off the retry loop of an s3fs file system (an attempt count, a class
    attribute rather than an option): one try each, the policy retries."""
    if hasattr(fs, "retries") and type(fs).__module__.startswith("s3fs"):
        fs.retries = 1


class RemoteReadError(DatasetError):
    """A remote read failed on every try, or with a failure not worth retrying.

    ``url``: the object (and byte range); ``reason``: the last failure and the tries.
    """

    def __init__(self, message: str, url: str = "", reason: str = "") -> None:
        super().__init__(message)
        self.url = url
        self.reason = reason

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (str(self), self.url, self.reason))


class ShortBodyError(OSError):
    """A byte range came back with fewer bytes than asked for."""


class Failure(NamedTuple):
    """What a failed try was: ``reason`` for messages, whether to retry, Retry-After."""

    reason: str
    transient: bool
    retry_after_s: float | None = None


def classify(exc: BaseException, policy: RetryPolicy | None = None) -> Failure | None:
    """The failure ``exc`` stands for, or None for errors callers handle themselves
    (not found, access denied, bad options, missing back-ends)."""
    s3 = _s3_failure(exc)
    if s3 is not None:
        return s3
    import aiohttp  # here, not at import: the CLI starts faster without it

    timeout = f" in {policy.timeout_s:g} s" if policy is not None else ""
    if isinstance(exc, ShortBodyError):
        return Failure(f"{exc} (cut in transit, or the file on the server is truncated)", True)
    if isinstance(exc, aiohttp.ClientResponseError):
        status = int(exc.status)
        reason = f"HTTP {status} {exc.message}".rstrip()
        transient = status >= 500 or status in _TRANSIENT_STATUS
        headers: Mapping[str, str] = exc.headers or {}
        return Failure(reason, transient, _retry_after(headers.get("Retry-After")))
    if isinstance(exc, aiohttp.ClientPayloadError):
        return Failure(f"body cut short ({_first_line(exc)})", True)
    if isinstance(exc, aiohttp.ClientSSLError):
        return Failure(f"TLS error ({_first_line(exc)})", False)
    if isinstance(exc, getattr(aiohttp, "ClientConnectorDNSError", ())):  # aiohttp >= 3.11
        return Failure(f"host not found ({_first_line(exc)})", False)  # a typo, mostly
    if isinstance(exc, TimeoutError):
        return Failure(f"no answer{timeout} (timeout)", True)
    if isinstance(exc, aiohttp.ClientConnectionError | ConnectionError):
        return Failure(f"connection failed ({_first_line(exc) or type(exc).__name__})", True)
    return _botocore_failure(exc)


def _s3_failure(exc: BaseException) -> Failure | None:
    """botocore ClientErrors (s3fs passes them on as the cause of an OSError)."""
    try:
        from botocore.exceptions import ClientError
    except ImportError:
        return None
    cause: BaseException | None = exc
    for _ in range(_CHAIN_DEPTH):
        if cause is None:
            return None
        if isinstance(cause, ClientError):
            break
        cause = cause.__cause__ or cause.__context__
    else:
        return None
    response = getattr(cause, "response", None) or {}
    meta = response.get("ResponseMetadata", {})
    status = int(meta.get("HTTPStatusCode") or 0)
    code = str(response.get("Error", {}).get("Code", ""))
    transient = status >= 500 or status in _TRANSIENT_STATUS or code in _TRANSIENT_S3_CODES
    if not transient:
        return None  # s3fs made it a FileNotFoundError / PermissionError / OSError
    retry_after = _retry_after(meta.get("HTTPHeaders", {}).get("retry-after"))
    named = code if code and code != str(status) else ""  # a HEAD has no body to name it
    return Failure(f"HTTP {status} {named}".rstrip(), True, retry_after)


def _botocore_failure(exc: BaseException) -> Failure | None:
    try:
        from botocore import exceptions as boto
    except ImportError:
        return None
    if isinstance(exc, boto.IncompleteReadError | boto.ResponseStreamingError):
        return Failure(f"body cut short ({_first_line(exc)})", True)
    if isinstance(exc, boto.ConnectTimeoutError | boto.ReadTimeoutError):
        return Failure(f"no answer ({_first_line(exc)})", True)
    if isinstance(exc, boto.HTTPClientError):
        return Failure(f"connection failed ({_first_line(exc)})", True)
    return None


def _retry_after(value: Any) -> float | None:
    """Seconds of a Retry-After header (delay seconds or an HTTP date), or None."""
    if value is None:
        return None
    text = str(value).strip()
    try:
        return max(float(text), 0.0)
    except ValueError:
        pass
    try:
        when = parsedate_to_datetime(text)
    except (TypeError, ValueError):
        return None
    return max(when.timestamp() - time.time(), 0.0)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else ""


def describe_key(key: str) -> str:
    """What the store key ``key`` holds, for messages: "sequence 'drive-0000',
    radar/cube", "the root metadata", "the frame index"."""
    if key == "zarr.json":
        return "the root metadata"
    if key == "index.parquet":
        return "the frame index"
    parts = key.split("/")
    if len(parts) >= 3 and parts[0] == "sequences":
        rest = parts[2:]
        for end in ("c", "zarr.json"):
            if end in rest:
                rest = rest[: rest.index(end)]
                break
        return f"sequence {parts[1]!r}, {'/'.join(rest) or 'group'}"
    return key


async def retrying(call: Callable[[], Awaitable[T]], policy: RetryPolicy, url: str, what: str) -> T:
    """``await call()``, retried as ``policy`` says; a :class:`RemoteReadError` when
    every try failed or a failure is not worth retrying.  Errors :func:`classify`
    leaves alone pass through."""
    started = time.monotonic()
    attempt = 0
    while True:
        try:
            return await call()
        except Exception as exc:
            failure = classify(exc, policy)
            if failure is None:
                raise
        # Raised here, outside the except block, the error carries no chain: its message
        # holds the failure, and back-end errors (aiohttp's, with their header maps) do
        # not pickle, so a chain would break the error's way out of a Dask worker.
        if not failure.transient:
            raise RemoteReadError(
                f"cannot read {what} at {url}: {failure.reason}; not retried: check the "
                "URL and that the server lets you read it",
                url,
                failure.reason,
            )
        if attempt == policy.retries:
            seconds = time.monotonic() - started
            reason = f"{failure.reason}, on all {policy.tries} tries in {seconds:.1f} s"
            raise RemoteReadError(
                f"cannot read {what} at {url}: {reason}; the server or the network keeps "
                "failing: rerun later, or retry for longer with --storage-option "
                f"retries=N (now {policy.retries}) or timeout=SECONDS",
                url,
                reason,
            )
        wait = policy.wait_s(attempt, failure.retry_after_s)
        log.debug(
            "%s: %s; retry %d of %d in %.2f s",
            url,
            failure.reason,
            attempt + 1,
            policy.retries,
            wait,
        )
        await asyncio.sleep(wait)
        attempt += 1
