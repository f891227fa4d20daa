"""Shared helpers of the CLI: error reporting, the options every command spells the
same way (``--json``, ``-o/--output``, ``--workers``, ...), JSON output and old
spellings of renamed options."""

from __future__ import annotations

import errno
import functools
import json
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import click

from rdbev_data.errors import RdbevError

if TYPE_CHECKING:
    from rich.progress import Progress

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


# The release that drops the old option spellings listed in each command's ``renamed``.
REMOVED_IN = "0.3"
# What --device accepts (rdbev_data.model.resolve_device checks the same names).
DEVICES = ("auto", "cpu", "cuda")
JSON_STDOUT = "-"


class Command(click.Command):
    """A click command whose old option spellings still work for one release.

    ``renamed`` maps an old spelling (``"--out"``) to the option that replaced it
    (``"--output"``).  The arguments are rewritten before click parses them, so the
    command has one option per meaning (what ``--help`` and the option tests see), and
    each old spelling used prints one ``warning: ... is deprecated`` line on stderr.
    """

    def __init__(self, *args: Any, renamed: Mapping[str, str] | None = None, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.renamed: dict[str, str] = dict(renamed or {})
        if self.renamed:
            old = "; ".join(f"{a} (use {b})" for a, b in self.renamed.items())
            note = f"Deprecated spellings, removed in {REMOVED_IN}: {old}."
            self.epilog = f"{self.epilog}\n\n{note}" if self.epilog else note

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        return super().parse_args(ctx, rename_options(args, self.renamed))


def rename_options(args: list[str], renamed: Mapping[str, str]) -> list[str]:
    """``args`` with each old spelling in ``renamed`` (also as ``--old=VALUE``) replaced by
    its new one, up to a ``--``; one deprecation line on stderr per old spelling used."""
    out: list[str] = []
    warned: set[str] = set()
    for i, arg in enumerate(args):
        if arg == "--":
            return out + args[i:]
        name, eq, value = arg.partition("=")
        if name in renamed:
            if name not in warned:
                warned.add(name)
                deprecation(name, renamed[name])
            arg = renamed[name] + eq + value
        out.append(arg)
    return out


def deprecation(old: str, new: str) -> None:
    """The one stderr line an old spelling prints."""
    click.echo(f"warning: {old} is deprecated; use {new} (removed in {REMOVED_IN})", err=True)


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


def workers_option(unit: str, note: str = "") -> Callable[[F], F]:
    """``--workers N``: task processes on this machine, one ``unit`` each (the library
    checks N >= 1, so a bad N is one error line); ``note`` ends the help."""
    return click.option(
        "--workers",
        type=int,
        default=1,
        show_default=True,
        help=f"Task processes on this machine (one {unit} each){note}.",
    )


def executor_options(unit: str) -> Callable[[F], F]:
    """``--workers N`` (:func:`workers_option`) and ``--scheduler ADDRESS`` (a Dask
    cluster): the options of every stage that runs through
    :func:`rdbev_data.parallel.make_executor`, which checks both."""

    def decorate(func: F) -> F:
        func = click.option(
            "--scheduler",
            help="Dask scheduler address tcp://HOST:PORT (or set DASK_SCHEDULER_ADDRESS).",
        )(func)
        return workers_option(unit)(func)

    return decorate


def loader_workers_option(func: F) -> F:
    """``--loader-workers N``: PyTorch DataLoader processes of each task."""
    return click.option(
        "--loader-workers",
        type=click.IntRange(min=0),
        default=0,
        show_default=True,
        help="DataLoader worker processes of each task (0: load in the task itself).",
    )(func)


def no_progress_option(func: F) -> F:
    """``--no-progress``: no progress bar (the commands that show one per step)."""
    return click.option("--no-progress", is_flag=True, help="No progress bar.")(func)


def output_option(
    help: str, *, name: str = "output", required: bool = True, path_type: Any = None
) -> Callable[[F], F]:
    """``-o/--output``: what the command writes (passed as ``name``)."""
    return click.option(
        "-o",
        "--output",
        name,
        required=required,
        type=click.Path() if path_type is None else path_type,
        help=help,
    )


def split_option(help: str, default: str = "val") -> Callable[[F], F]:
    """``--split train|val|all`` (:data:`rdbev_data.eval.SPLITS`; "all": every sequence)."""
    from rdbev_data.eval.evaluation import SPLITS

    return click.option(
        "--split", type=click.Choice(SPLITS), default=default, show_default=True, help=help
    )


def res_option(*, required: bool = False, help: str = "Label resolution (m).") -> Callable[[F], F]:
    """``--res METRES`` as a float; the paper's 0.5 m (GridSpec's default) unless required."""
    from rdbev_data.config import GridSpec

    if required:
        return click.option("--res", type=float, required=True, metavar="METRES", help=help)
    return click.option(
        "--res", type=float, default=GridSpec.res_m, show_default=True, metavar="METRES", help=help
    )


def choice_option(
    *decls: str, choices: Sequence[str], help: str | None = None, default: str | None = None
) -> Callable[[F], F]:
    """An option (click's ``decls``: ``"--format", "fmt"``) taking one of ``choices``; a
    ``default`` is shown in ``--help`` (None: the option is None when not given, and
    ``help`` says what the library then takes)."""
    return click.option(
        *decls,
        type=click.Choice(choices),
        default=default,
        show_default=default is not None,
        help=help,
    )


def device_option(func: F) -> F:
    """``--device auto|cpu|cuda``."""
    return choice_option(
        "--device", choices=DEVICES, default="auto", help="auto = CUDA when available."
    )(func)


# click's value for a bare ``--json`` (the old flag spelling): not a path anyone types.
_BARE_JSON = "\0bare --json"
# ctx.meta key set when the bare --json was given (for a command whose old flag meant
# more than "JSON on stdout", like ``rdbev info --json -o FILE``).
BARE_JSON_META = "rdbev.bare_json"


def json_option(what: str) -> Callable[[F], F]:
    """``--json FILE|-`` as ``json_path`` (None when not given), the same in every command:
    FILE gets ``what`` as JSON and the usual text still goes to stdout; ``-`` prints only
    the JSON, on stdout.  A bare ``--json`` (the flag of 0.1, click's ``flag_value``) is
    ``-`` with a deprecation line until :data:`REMOVED_IN`.  Write the output with
    :func:`echo_report`."""
    return click.option(
        "--json",
        "json_path",
        is_flag=False,
        flag_value=_BARE_JSON,
        default=None,
        metavar="FILE|-",
        callback=_check_json_path,
        help=f"Write {what} as JSON to FILE (the text still goes to stdout); "
        "'-': print only the JSON, on stdout.",
    )


def _check_json_path(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    """Refuse, before any work, a --json FILE that cannot be written or that is not an
    earlier JSON output: ``rdbev inspect --json a.pcap b.pcap`` (the old flag form before
    the arguments) would otherwise overwrite the log a.pcap."""
    if value == _BARE_JSON:
        deprecation("--json without a value", "--json -")
        ctx.meta[BARE_JSON_META] = True
        return JSON_STDOUT
    if value is None or value == JSON_STDOUT:
        return value
    path = Path(value)
    if path.is_dir():
        raise click.BadParameter(
            f"{value} is a folder; --json takes a FILE to write, or '-' for stdout"
        )
    if not path.parent.is_dir():
        raise click.BadParameter(f"{value}: folder {path.parent} does not exist; create it first")
    if path.is_file() and not _is_json_text(path):
        raise click.BadParameter(
            f"{value} exists and is not JSON: not overwriting it. --json takes a FILE: give a "
            "new one, or '-' for stdout"
        )
    return value


def _is_json_text(path: Path) -> bool:
    """Whether the file is empty or starts like a JSON object or list."""
    with open(path, "rb") as fh:
        head = fh.read(4096).lstrip()
    return not head or head[:1] in (b"{", b"[")


def echo_report(json_path: str | None, data: Any, text: str | Callable[[], None]) -> None:
    """A command's result as :func:`json_option` says: ``data`` as JSON to ``json_path``
    when given, and ``text`` (a string, or a function that echoes it) on stdout unless
    the JSON went there."""
    if json_path is not None:
        echo_json(data, json_path)
    if text_wanted(json_path):
        if callable(text):
            text()
        else:
            click.echo(text)


def text_wanted(json_path: str | None) -> bool:
    """Whether a command prints its text: not when ``--json -`` put the JSON on stdout."""
    return json_path != JSON_STDOUT


def progress_bar(label: str = "{task.description}", json_path: str | None = None) -> Progress:
    """A rich progress bar on stderr to use as a context manager: ``label`` (a format of
    the task, e.g. ``"{task.description}"``), the bar, done/total and the elapsed time;
    gone when done, and shown only on a terminal, unless ``--json -`` (``json_path``)
    owns stdout."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    console = Console(stderr=True)
    return Progress(
        TextColumn(label),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=True,
        disable=not text_wanted(json_path) or not console.is_terminal,
    )


@contextmanager
def sequence_progress(
    label: str, json_path: str | None
) -> Iterator[Callable[[str, int, int], None]]:
    """A progress bar on stderr with one row per sequence, ``label SEQ [bar] done/total``,
    shown on a terminal unless ``--json -`` owns stdout.  Yields the
    ``progress(seq_id, done, total)`` callback the library's per-sequence stages take."""
    from rich.progress import TaskID

    with progress_bar(f"{label} {{task.description}}", json_path) as bar:
        tasks: dict[str, TaskID] = {}

        def progress(seq_id: str, done: int, total: int) -> None:
            if seq_id not in tasks:
                tasks[seq_id] = bar.add_task(seq_id, total=total)
            bar.update(tasks[seq_id], completed=done)

        yield progress


def sequence_stage(label: str) -> Callable[[Callable[..., Any]], Callable[..., None]]:
    """For a command that runs a per-sequence library stage (``labels``, ``calibrate``):
    the command gets ``progress``, the :func:`sequence_progress` callback of ``label``,
    shown while it runs, and returns ``(data, text)``, reported by :func:`echo_report`
    once the bar is gone.  The command takes ``json_path`` (:func:`json_option`)."""

    def decorate(func: Callable[..., Any]) -> Callable[..., None]:
        @functools.wraps(func)
        def wrapper(*args: Any, json_path: str | None, **kwargs: Any) -> None:
            with sequence_progress(label, json_path) as progress:
                data, text = func(*args, json_path=json_path, progress=progress, **kwargs)
            echo_report(json_path, data, text)

        return wrapper

    return decorate


def predictions_summary(path: str, **record: Any) -> dict[str, Any]:
    """What ``baselines`` and ``predict`` report of the predictions store they wrote:
    ``record`` (method, split, ...), then its resolution, sequences, frames and producer."""
    from rdbev_data.eval import open_predictions

    preds = open_predictions(path)
    ids = preds.sequence_ids()
    return {
        "path": str(path),
        **record,
        "res": preds.res,
        "sequences": len(ids),
        "frames": sum(int(preds.probs(seq_id).shape[0]) for seq_id in ids),
        "producer": preds.producer,
    }


def echo_json(data: Any, path: str | None = None) -> None:
    """Write ``data`` as JSON to ``path`` or stdout (None or ``-``)."""
    text = json.dumps(data, indent=2, sort_keys=False, default=_default)
    if path and path != JSON_STDOUT:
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
