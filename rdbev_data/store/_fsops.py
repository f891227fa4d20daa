"""Local-filesystem steps that make writes atomic: temporary folders, renames into
place (and swaps of a finished node with the one it replaces), leftover clean-up,
consolidated metadata, and OS errors that name the path being written."""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import os
import re
import shutil
import socket
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import zarr
from zarr.errors import ZarrUserWarning
from zarr.storage import LocalStore

from ..errors import DatasetError, DatasetNotFoundError
from ._layout import OLD_PREFIX, TEMP_PREFIX
from ._remote import TempHidingStore, local_path

__all__ = [
    "consolidate",
    "consolidated_nodes",
    "exchange",
    "held_by_other_writer",
    "mark_owner",
    "move_in",
    "find_partials",
    "names_path",
    "publish",
    "read_node_attrs",
    "remove_dead_leftovers",
    "remove_stale_partials",
    "remove_tree",
    "write_json",
]

# A file in a temporary node's folder naming the process writing it; zarr ignores it.
_OWNER_FILE = ".rdbev-writer.json"
# A file in a staged node (finished, waiting to replace a node): it moves with the node's
# folder, so after a swap it tells the new node from the old one at the staged name.
STAGED_MARK = ".rdbev-staged"

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2

# Files are written under a temporary name ending in ".partial" and renamed into place:
# zarr-python's LocalStore names them "<stem>.<32 hex digits>.partial", write_json
# "<name>.<pid>.partial".  A killed writer leaves them behind; readers ignore them.
PARTIAL_SUFFIX = ".partial"
_PID_PARTIAL = re.compile(r"\.([0-9]+)\.partial$")
# A .partial file untouched for this long is not being written (zarr writes one file in
# one call: a shard of 16 reference cubes is 26 MB).  zarr's names carry no pid, so age
# is what tells a dead writer's file from one being written right now.
STALE_PARTIAL_S = 600.0


def mark_owner(folder: Path) -> None:
    """Record in ``folder`` (a temporary node) which process is writing it."""
    owner = {"host": socket.gethostname(), "pid": os.getpid()}
    with names_path(folder):
        folder.mkdir(parents=True, exist_ok=True)
        (folder / _OWNER_FILE).write_text(json.dumps(owner), "utf-8")


def _owner(folder: Path) -> Any:
    try:
        return json.loads((folder / _OWNER_FILE).read_text("utf-8"))
    except (OSError, ValueError):
        return None


def read_node_attrs(folder: Path) -> dict[str, Any] | None:
    """Attributes of the zarr node in ``folder``, or None when it has no zarr.json."""
    try:
        meta = json.loads((folder / "zarr.json").read_text("utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{folder / 'zarr.json'}: unreadable zarr metadata ({exc})") from None
    attrs = meta.get("attributes", {}) if isinstance(meta, dict) else {}
    return attrs if isinstance(attrs, dict) else {}


def held_by_other_writer(folder: Path) -> bool:
    """Whether another live process on this host is writing the temporary ``folder``."""
    owner = _owner(folder)
    return _alive(owner) and owner.get("pid") != os.getpid()


def _alive(owner: Any) -> bool:
    if not isinstance(owner, dict) or owner.get("host") != socket.gethostname():
        return False
    pid = owner.get("pid")
    if not isinstance(pid, int):
        return False
    if pid == os.getpid():
        return True  # another writer object of this very process is at work
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):  # no such process, or no pid at all
        return False
    except PermissionError:
        return True
    return True


def remove_dead_leftovers(folder: Path, name: str | None = None) -> list[str]:
    """Remove the temporary nodes (folders or files) that interrupted writers left in
    ``folder``; returns the names removed.

    With ``name``, only ``.tmp-<name>-<pid>`` and ``.old-<name>-<pid>`` (the names
    :func:`temp_name` and :func:`publish` give a node ``name`` on its way into place),
    since ``folder`` may hold other files (an export's parent folder).  Without, every
    ``.tmp-*`` and ``.old-*`` entry of ``folder`` (a folder of the store's own, such as
    a dataset's ``sequences/``).  Nodes of a live writer on this host are kept: the one
    its owner file names (:func:`mark_owner`), or with ``name`` and no owner file, the
    ``<pid>`` its name ends in."""
    removed: list[str] = []
    if not folder.is_dir():
        return removed
    heads = (TEMP_PREFIX + (name or ""), OLD_PREFIX + (name or ""))
    for entry in sorted(folder.iterdir()):
        if not entry.name.startswith(heads):
            continue
        if name is not None and not _token(entry.name, name).isdigit():
            continue
        owner = _owner(entry)
        if _alive(owner) if owner is not None else name is not None and _pid_alive(entry.name):
            continue
        remove_tree(entry, ignore_errors=True)
        removed.append(entry.name)
    return removed


def _token(entry: str, name: str) -> str:
    """The token after ``<prefix><name>-`` in the temporary name ``entry``, else ""."""
    rest = entry[len(TEMP_PREFIX) :] if entry.startswith(TEMP_PREFIX) else entry[len(OLD_PREFIX) :]
    return rest[len(name) + 1 :] if rest.startswith(f"{name}-") else ""


def find_partials(root: Path) -> tuple[list[Path], bool]:
    """The ``*.partial`` files (temporary files of interrupted writes) anywhere in the
    dataset folder ``root`` outside temporary nodes (``.tmp-*``, ``.old-*``: those go
    with their node), sorted; and whether a live writer on this host holds a temporary
    node or file anywhere in ``root``."""
    found: list[Path] = []
    live = False
    for dirpath, dirnames, filenames in os.walk(root):
        here = Path(dirpath)
        for name in [d for d in dirnames if d.startswith((TEMP_PREFIX, OLD_PREFIX))]:
            dirnames.remove(name)
            live = live or _alive(_owner(here / name)) or _pid_alive(name)
        for name in filenames:
            if name.startswith(TEMP_PREFIX):
                live = live or _pid_alive(name)
            elif name.endswith(PARTIAL_SUFFIX):
                found.append(here / name)
    return sorted(found), live


def _pid_alive(name: str) -> bool:
    """Whether ``name`` ends in ``-<pid>`` of a process running on this host."""
    head, _, pid = name.rpartition("-")
    return bool(head) and pid.isdigit() and _alive({"host": socket.gethostname(), "pid": int(pid)})


def remove_stale_partials(root: Path, *, now: float | None = None) -> list[str]:
    """Remove the ``*.partial`` files of dead writers in the dataset folder ``root``;
    returns their paths relative to ``root``.

    Only when no live writer on this host holds a temporary node or file in the dataset
    (nothing is being written), and only files whose writer is gone: ``write_json``'s
    (named by pid) when that process no longer runs, zarr's (no pid in the name) when
    untouched for :data:`STALE_PARTIAL_S` seconds, so that a write in progress on
    another host keeps its file."""
    found, live = find_partials(root)
    if live:
        return []
    now = time.time() if now is None else now
    removed: list[str] = []
    for path in found:
        match = _PID_PARTIAL.search(path.name)
        try:
            if match and not _alive({"host": socket.gethostname(), "pid": int(match[1])}):
                stale = True
            else:
                stale = now - path.stat().st_mtime > STALE_PARTIAL_S
            if stale:
                path.unlink()
                removed.append(path.relative_to(root).as_posix())
        except FileNotFoundError:
            continue  # renamed into place or removed meanwhile
    return removed


def publish(tmp: Path, final: Path, *, replace: bool) -> None:
    """Rename the finished node ``tmp`` (a folder, or a file) to ``final``.

    With ``replace`` an existing ``final`` is first renamed aside (to
    ``.old-<name>-<pid>``), then removed, so readers see either the old node or the new
    one, never a mix.  Without it an existing ``final`` is a :class:`DatasetError`, and
    so is a ``final`` that another process renamed into place meanwhile.
    """
    old: Path | None = None
    if final.exists() or final.is_symlink():
        if not replace:
            raise DatasetError(f"{final} already exists; not replacing it")
        old = final.with_name(f"{OLD_PREFIX}{final.name}-{os.getpid()}")
        remove_tree(old)
        os.rename(final, old)
    try:
        os.rename(tmp, final)
    except OSError as exc:
        if old is not None:
            os.rename(old, final)
        if exc.errno in (errno.EEXIST, errno.ENOTEMPTY):
            raise DatasetError(f"{final} was written by another process meanwhile") from None
        raise
    if old is not None:
        remove_tree(old, ignore_errors=True)
    if final.is_dir():
        (final / _OWNER_FILE).unlink(missing_ok=True)


def exchange(a: Path, b: Path) -> bool:
    """Swap the existing paths ``a`` and ``b`` in one step (Linux ``renameat2`` with
    ``RENAME_EXCHANGE``), so that neither name is ever missing; False (and nothing
    changed) where the system or the filesystem cannot."""
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    renameat2 = getattr(libc, "renameat2", None)
    if renameat2 is None:
        return False
    renameat2.argtypes = [
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_uint,
    ]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EXDEV):
        return False
    raise OSError(code, os.strerror(code), str(a), None, str(b))


def move_in(staged: Path, final: Path, trash: Path) -> None:
    """Put the staged node ``staged`` (marked with :data:`STAGED_MARK`) at ``final``.

    An existing ``final`` is swapped out in one step where the filesystem allows (it then
    sits at ``staged``, unmarked), else renamed to ``trash`` first.  Safe to repeat after
    a crash at any point: a marked ``staged`` is still to be moved in, an unmarked one is
    the old node."""
    if (staged / STAGED_MARK).is_file():
        if not final.exists():
            os.rename(staged, final)
        elif not exchange(staged, final):
            remove_tree(trash)
            os.rename(final, trash)
            os.rename(staged, final)
    (final / STAGED_MARK).unlink(missing_ok=True)


def write_json(path: Path, value: Any) -> None:
    """Write ``value`` as JSON to ``path`` atomically (temporary file, then rename)."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}.partial")
    try:
        with names_path(path):
            tmp.write_text(json.dumps(value), "utf-8")
            os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def names_path(path: Path) -> Iterator[None]:
    """Give an OS error raised while writing ``path`` that name when it has none: a
    full disk fails in ``write()``, which names no file, and the user must learn where."""
    try:
        yield
    except OSError as exc:
        if exc.filename is not None:
            raise
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc


def _root_json(location: str | Path, action: str) -> Path:
    """The root ``zarr.json`` of the local dataset at ``location`` (``action`` names
    what needs it when ``location`` is a URL); a :class:`DatasetNotFoundError` when
    there is none."""
    path = local_path(location, action)
    if not (path / "zarr.json").is_file():
        raise DatasetNotFoundError(
            f"no dataset at {str(path)!r} (no zarr.json there): check the path"
        )
    return path / "zarr.json"


def consolidate(location: str | Path) -> None:
    """Rewrite the consolidated metadata of a local dataset (after labels were added),
    leaving out nodes still being written, so remote readers see every finished node."""
    path = _root_json(location, "consolidate").parent
    store = TempHidingStore(LocalStore(path))
    with names_path(path / "zarr.json"), warnings.catch_warnings():
        warnings.simplefilter("ignore", ZarrUserWarning)
        zarr.consolidate_metadata(store, zarr_format=3)


def consolidated_nodes(location: str | Path) -> frozenset[str]:
    """The node names (``sequences/<id>/labels/<res>``, ...) the consolidated metadata of
    the local dataset at ``location`` lists; empty when it has none.  Reads only the root
    ``zarr.json``: a cheap check of whether :func:`consolidate` still has work to do."""
    path = _root_json(location, "read the consolidated metadata of")
    try:
        with names_path(path):
            record = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DatasetError(
            f"{path}: not JSON ({exc}); the dataset's root record is damaged"
        ) from None
    consolidated = record.get("consolidated_metadata") if isinstance(record, dict) else None
    listed = consolidated.get("metadata") if isinstance(consolidated, dict) else None
    return frozenset(listed) if isinstance(listed, dict) else frozenset()


def remove_tree(path: Path, *, ignore_errors: bool = False) -> None:
    """Remove the folder, file or link ``path``; nothing when it is missing.  With
    ``ignore_errors`` what cannot be removed stays, as with ``shutil.rmtree``'s (for
    clean-up that another process may be doing at the same time)."""
    try:
        if path.is_symlink() or not path.is_dir():
            path.unlink()
        else:
            shutil.rmtree(path, ignore_errors=ignore_errors)
    except FileNotFoundError:
        pass
    except OSError:
        if not ignore_errors:
            raise
