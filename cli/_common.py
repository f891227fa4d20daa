"""Shared helpers of the CLI: error reporting, JSON output, progress."""

from __future__ import annotations

import errno
import functools
import json
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import click

from rdbev_data.errors import RdbevError

F = TypeVar("F", bound=Callable[..., Any])

_DISK_FULL = (errno.ENOSPC, errno.EDQUOT)


def reports_errors(func: F) -> F:
    """Turn an :class:`RdbevError` (and OS errors on user paths) into one stderr line
    and exit code 1, as the CLI contract says: never a traceback for bad input."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except RdbevError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(1)
        except OSError as exc:
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            hint = (
                "; free space on that disk, then rerun the same command"
                if exc.errno in _DISK_FULL
                else ""
            )
            click.echo(f"error: {where}{exc.strerror or exc}{hint}", err=True)
            sys.exit(1)
        except KeyboardInterrupt:
            click.echo(
                "interrupted: rerun the same command to finish; nothing complete was lost", err=True
            )
            sys.exit(130)

    return wrapper  # type: ignore[return-value]


def storage_options_option(func: F) -> F:
    """``--storage-option KEY=VALUE`` (repeatable) as the ``storage_options`` tuple; the
    command parses it with :func:`rdbev_data.store.parse_storage_options`, inside
    :func:`reports_errors`, so a bad pair is one error line."""
    return click.option(
        "--storage-option",
        "storage_options",
        multiple=True,
        metavar="KEY=VALUE",
        help=(
            "fsspec option for URL inputs (repeatable), e.g. anon=true; retries=N, "
            "timeout=SECONDS, retry_backoff=SECONDS and retry_backoff_max=SECONDS set "
            "how remote reads are retried (defaults 10, 30, 1, 20)."
        ),
    )(func)


def executor_options(unit: str) -> Callable[[F], F]:
    """``--workers N`` (local processes, one ``unit`` each) and ``--scheduler ADDRESS``
    (a Dask cluster): the options of every stage that runs through
    :func:`rdbev_data.parallel.make_executor`, which checks both."""

    def decorate(func: F) -> F:
        func = click.option(
            "--scheduler",
            help="Dask scheduler address tcp://HOST:PORT (or set DASK_SCHEDULER_ADDRESS).",
        )(func)
        return click.option(
            "--workers",
            type=int,
            default=1,
            show_default=True,
            help=f"Local processes (one {unit} each).",
        )(func)

    return decorate


def echo_json(data: Any, path: str | None = None) -> None:
    """Write ``data`` as JSON to ``path`` or stdout."""
    text = json.dumps(data, indent=2, sort_keys=False, default=_default)
    if path and path != "-":
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
    else:
        click.echo(text)


def _default(value: Any) -> Any:
    import numpy as np

    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
