"""Where a dataset lives: a local folder or a URL read through fsspec.

A :class:`Location` names where a dataset (or a predictions store) lives and opens its
zarr store for the current process on first use.  It holds no open file or connection
until then and reopens after a fork (DataLoader workers) or unpickling, because an
aiohttp session made in one process must not be used in another.

Remote datasets are opened from their consolidated metadata, so opening costs two
small requests (a range probe and the root ``zarr.json``) plus one for
``index.parquet`` (on S3, s3fs adds a HEAD before each whole-object read: five).
Shards are read with HTTP range requests; a server that ignores ranges
(``python -m http.server`` does) is detected by the probe and served by fetching
whole shard files, keeping the last two in memory.  Every remote read goes through
:class:`RetryingStore`, which retries it as the storage options' :class:`RetryPolicy`
says (``_retry``).  Remote datasets are read-only: write locally, then upload the folder.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import warnings
from collections import OrderedDict
from collections.abc import AsyncIterator, Iterable
from pathlib import Path
from typing import Any

import zarr
from zarr.abc.store import ByteRequest, OffsetByteRequest, RangeByteRequest, SuffixByteRequest
from zarr.core.buffer import Buffer, BufferPrototype, default_buffer_prototype
from zarr.core.sync import sync
from zarr.errors import ZarrUserWarning
from zarr.storage import FsspecStore, LocalStore, WrapperStore

from ..errors import DatasetError, DatasetNotFoundError
from ._layout import OLD_PREFIX, TEMP_PREFIX
from ._retry import (
    RemoteReadError,
    RetryPolicy,
    ShortBodyError,
    backend_options,
    describe_key,
    retrying,
    single_try_backend,
    split_retry_options,
)

__all__ = [
    "Location",
    "RetryingStore",
    "TempHidingStore",
    "is_url",
    "local_path",
    "parse_storage_options",
]

log = logging.getLogger("rdbev_data.store")

_CACHED_OBJECTS = 2


def is_url(location: str | Path) -> bool:
    """True for ``scheme://...`` locations other than ``file://``."""
    text = str(location)
    return "://" in text and not text.startswith("file://")


def local_path(location: str | Path, action: str) -> Path:
    """The local folder of ``location``; URLs are refused for ``action`` (e.g. "write")."""
    if is_url(location):
        raise DatasetError(
            f"cannot {action} {str(location)!r}: only local datasets can be written; "
            "write locally, then upload the folder"
        )
    text = str(location)
    if text.startswith("file://"):
        text = text[len("file://") :]
    return Path(text).expanduser()


def parse_storage_options(pairs: Iterable[str]) -> dict[str, Any]:
    """``["anon=true", "client_kwargs={...}"]`` -> fsspec storage options.

    Each value is read as JSON when it parses (numbers, true/false, objects), else as text.
    """
    options: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise DatasetError(f"storage option {pair!r} is not KEY=VALUE, e.g. anon=true")
        try:
            options[key] = json.loads(value)
        except json.JSONDecodeError:
            options[key] = value
    return options


class Location:
    """A local folder or a URL (read through fsspec with ``storage_options``, which a
    local path refuses); opens its zarr store lazily, once per process.

    ``location`` is the path or URL as text, ``is_remote`` whether it is a URL.
    """

    def __init__(self, location: str | Path, storage_options: dict[str, Any] | None = None) -> None:
        self.is_remote = is_url(location)
        self.storage_options = dict(storage_options or {})
        if self.is_remote:
            self.location = str(location).rstrip("/")
            split_retry_options(self.storage_options)  # a bad value fails here, not mid-run
        else:
            self.location = str(local_path(location, "read"))
            if self.storage_options:
                raise DatasetError(
                    f"storage options {sorted(self.storage_options)!r} given for the local "
                    f"path {self.location!r}; they apply to URLs only"
                )
        self._pid = -1
        self._store: Any = None
        self._root: zarr.Group | None = None

    def __getstate__(self) -> dict[str, Any]:
        return {
            "is_remote": self.is_remote,
            "location": self.location,
            "storage_options": self.storage_options,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._pid, self._store, self._root = -1, None, None

    def _fresh(self) -> bool:
        return self._pid == os.getpid()

    def store(self) -> Any:
        """The zarr store for this process (read-only)."""
        if not self._fresh() or self._store is None:
            self._pid = os.getpid()
            self._root = None
            self._store = self._open_remote() if self.is_remote else self._open_local()
        return self._store

    def root(self) -> zarr.Group:
        """The root group; remote ones from their consolidated metadata."""
        store = self.store()
        if self._root is None:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ZarrUserWarning)
                    self._root = zarr.open_group(
                        store,
                        mode="r",
                        zarr_format=3,
                        use_consolidated=self.is_remote,
                    )
            except (FileNotFoundError, zarr.errors.NodeNotFoundError):
                raise DatasetNotFoundError(
                    f"no dataset at {self.location!r} (no zarr.json there): check the path"
                ) from None
            except ValueError as exc:
                raise DatasetError(
                    f"{self.location!r} is not a readable rdbev dataset ({exc}); "
                    "if it is remote, its consolidated metadata may be missing: run "
                    "rdbev_data.store.consolidate() on the original"
                ) from None
        return self._root

    def read_bytes(self, key: str) -> bytes | None:
        """Whole object ``key`` (e.g. "index.parquet"), or None when absent."""
        if not self.is_remote:
            try:
                return (Path(self.location) / key).read_bytes()
            except FileNotFoundError:
                return None
        value = sync(self.store().get(key, default_buffer_prototype()))
        return None if value is None else value.to_bytes()

    def _open_local(self) -> LocalStore:
        root = Path(self.location)
        if not (root / "zarr.json").is_file():
            raise DatasetNotFoundError(
                f"no dataset at {self.location!r}"
                + (" (the folder has no zarr.json)" if root.is_dir() else "")
                + ": check the path"
            )
        return LocalStore(root, read_only=True)

    def _open_error(self, exc: Exception) -> DatasetError:
        """The one line for ``exc``, raised while opening the remote store."""
        if isinstance(exc, PermissionError):
            return DatasetError(
                f"cannot read {self.location!r}: access denied ({exc}); check the credentials "
                "(e.g. --storage-option key=... --storage-option secret=...)"
            )
        if isinstance(exc, ImportError):
            hint = (
                "; install the fsspec back-end for this protocol (s3fs for s3://, gcsfs for gs://)"
            )
        elif isinstance(exc, TypeError):
            # fsspec back-ends pass unknown storage options on as keywords; s3fs only when
            # it first connects.
            hint = f"; check the storage options {sorted(self.storage_options)!r}"
        elif isinstance(exc, OSError | ValueError):
            hint = ""
        else:  # botocore's: no credentials, no endpoint
            hint = (
                "; pass credentials as storage options (key=..., secret=...), anon=true for "
                "a public bucket, or endpoint_url=... for an S3-compatible server"
            )
        return DatasetError(f"cannot read {self.location!r}: {exc}{hint}")

    def _open_remote(self) -> Any:
        policy, options = split_retry_options(self.storage_options)
        protocol = self.location.split("://", 1)[0].lower()
        try:
            inner = FsspecStore.from_url(
                self.location,
                storage_options=backend_options(protocol, policy, options),
                read_only=True,
            )
        except (ImportError, ValueError, TypeError) as exc:
            raise self._open_error(exc) from None
        single_try_backend(inner.fs)
        store = RetryingStore(inner, policy, self.location)
        probe = self._probe(store)
        if len(probe) != 1:
            log.warning(
                "%s: the server ignores HTTP range requests; reading whole shard files",
                self.location,
            )
            return WholeObjectStore(store)
        return store

    def _probe(self, store: RetryingStore) -> bytes:
        """The first byte of zarr.json: shows the dataset is there and whether the server
        honours byte ranges (one that does not sends the whole file)."""
        try:
            probe = sync(store.get("zarr.json", default_buffer_prototype(), RangeByteRequest(0, 1)))
        except RemoteReadError:
            raise
        except _probe_errors() as exc:
            raise self._open_error(exc) from None
        if probe is None:
            raise DatasetNotFoundError(
                f"no dataset at {self.location!r} (no zarr.json there): check the URL"
            )
        return probe.to_bytes()


def _probe_errors() -> tuple[type[Exception], ...]:
    """What the first read of a remote store raises for a bad location, options or
    credentials: OS errors, TypeError (unknown storage options) and botocore's errors
    (no credentials, no endpoint), which are not OSErrors."""
    try:
        from botocore.exceptions import BotoCoreError
    except ImportError:
        return (OSError, TypeError)
    return (OSError, TypeError, BotoCoreError)


class RetryingStore(WrapperStore[Any]):
    """Reads of a remote store, retried by a :class:`RetryPolicy` (see ``_retry``); a
    byte range answered with fewer bytes than asked for is a failed try, never data
    (zarr asks for ranges inside the object: chunks by the shard index, the index as
    the last bytes of its shard)."""

    def __init__(self, store: Any, policy: RetryPolicy, location: str) -> None:
        super().__init__(store)
        self.policy = policy
        self.location = location

    async def get(
        self, key: str, prototype: BufferPrototype, byte_range: ByteRequest | None = None
    ) -> Buffer | None:
        async def once() -> Buffer | None:
            value: Buffer | None = await self._store.get(key, prototype, byte_range)
            want = _range_length(byte_range)
            if value is not None and want is not None and len(value) < want:
                raise ShortBodyError(f"short body: {len(value)} of {want} bytes")
            return value

        return await retrying(once, self.policy, self._url(key, byte_range), describe_key(key))

    async def get_partial_values(
        self, prototype: BufferPrototype, key_ranges: Iterable[tuple[str, ByteRequest | None]]
    ) -> list[Buffer | None]:
        return list(
            await asyncio.gather(*(self.get(key, prototype, rng) for key, rng in key_ranges))
        )

    def _url(self, key: str, byte_range: ByteRequest | None) -> str:
        url = f"{self.location}/{key}"
        if isinstance(byte_range, RangeByteRequest):
            return f"{url} (bytes {byte_range.start}-{byte_range.end - 1})"
        if isinstance(byte_range, SuffixByteRequest):
            return f"{url} (last {byte_range.suffix} bytes)"
        if isinstance(byte_range, OffsetByteRequest):
            return f"{url} (from byte {byte_range.offset})"
        return url


class WholeObjectStore(WrapperStore[Any]):
    """Serves byte-range reads from whole objects, for servers without range support."""

    def __init__(self, store: Any) -> None:
        super().__init__(store)
        self._cache: OrderedDict[str, Buffer] = OrderedDict()

    async def get(
        self, key: str, prototype: BufferPrototype, byte_range: ByteRequest | None = None
    ) -> Buffer | None:
        if byte_range is None:
            return await self._store.get(key, prototype)
        whole = self._cache.get(key)
        if whole is None:
            whole = await self._store.get(key, prototype)
            if whole is None:
                return None
            self._cache[key] = whole
            while len(self._cache) > _CACHED_OBJECTS:
                self._cache.popitem(last=False)
        self._cache.move_to_end(key)
        data = whole.to_bytes()
        if isinstance(byte_range, RangeByteRequest):
            part = data[byte_range.start : byte_range.end]
        elif isinstance(byte_range, OffsetByteRequest):
            part = data[byte_range.offset :]
        elif isinstance(byte_range, SuffixByteRequest):
            part = data[len(data) - byte_range.suffix :]
        else:  # pragma: no cover - zarr defines only the three kinds
            raise TypeError(f"unknown byte range {byte_range!r}")
        return prototype.buffer.from_bytes(part)

    async def get_partial_values(
        self, prototype: BufferPrototype, key_ranges: Iterable[tuple[str, ByteRequest | None]]
    ) -> list[Buffer | None]:
        return [await self.get(key, prototype, byte_range) for key, byte_range in key_ranges]


def _range_length(byte_range: ByteRequest | None) -> int | None:
    """Bytes a range request must return, or None when it depends on the object."""
    if isinstance(byte_range, RangeByteRequest):
        return byte_range.end - byte_range.start
    if isinstance(byte_range, SuffixByteRequest):
        return byte_range.suffix
    return None


def _hidden(name: str) -> bool:
    return name.startswith((TEMP_PREFIX, OLD_PREFIX))


class TempHidingStore(WrapperStore[Any]):
    """Hides nodes being written (``.tmp-*``, ``.old-*``) from listings, so that
    consolidated metadata never records a half-written sequence or label set."""

    async def list_dir(self, prefix: str) -> AsyncIterator[str]:
        async for name in self._store.list_dir(prefix):
            if not _hidden(name):
                yield name

    async def list_prefix(self, prefix: str) -> AsyncIterator[str]:
        async for key in self._store.list_prefix(prefix):
            if not any(_hidden(part) for part in key.split("/")):
                yield key

    async def list(self) -> AsyncIterator[str]:
        async for key in self._store.list():
            if not any(_hidden(part) for part in key.split("/")):
                yield key
