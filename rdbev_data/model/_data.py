"""A torch ``Dataset`` of (RD cube, BEV targets) frames of one split of an rdbev dataset.

One item (a dict of tensors) per frame:

- ``"rd"``: float32 (n_chirps, 2 n_rx, R, D).  The stored int16 cube (chirp, rx, range,
  doppler, re/im) is reordered so that the channels of each chirp are
  ``[re rx0, ..., re rx(n-1), im rx0, ..., im rx(n-1)]`` (:func:`cube_to_input`);
  values are the raw ADC-scale numbers (the network normalises them).
- ``"target"``: float32 (H, W), 1 where the label state is 3 (occupied), else 0.
- ``"sup"``: bool (H, W), M_sup = state >= 2 (free or occupied, in the radar HFOV).
- ``"unknown"``: bool (H, W), state == 1 (in the HFOV, not observable by LiDAR).
- ``"index"``: int64, the item's position; :meth:`RdBevFrames.locate` maps it to
  (sequence id, frame in sequence).

``frames[[i, j, ...]]`` gives the batch of those frames (each tensor with a leading
batch axis); :func:`batch_loader` is a DataLoader built on that, the one training and
prediction use.

Zarr handles are opened on the first ``__getitem__`` of each process (and reopened after
a fork), never in ``__init__``, so DataLoader workers each hold their own.  An
:class:`~rdbev_data.errors.RdbevError` raised in a worker (a remote read that failed on
every try, a corrupt frame) reaches the caller of :func:`batch_loader` with its own
one-line message, not torch's "Caught ... in DataLoader worker" traceback text.
"""

from __future__ import annotations

import functools
import math
import os
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numba
import numcodecs.blosc
import numpy as np
import torch
from torch.utils.data import BatchSampler, DataLoader, Dataset, Sampler, get_worker_info

from ..config import GridSpec, RigConfig, format_res
from ..errors import LabelError, ModelError, RdbevError
from ._config import grid_for_res

# The release that drops ``workers=`` where it meant DataLoader processes (the CLI's
# old spellings go in the same release).
WORKERS_REMOVED_IN = "0.3"


class EmptySplitError(ModelError):
    """The requested split of the dataset holds no frames."""


def cube_to_input(cube: np.ndarray, out: torch.Tensor | None = None) -> torch.Tensor:
    """int16 (C, rx, R, D, 2) -> float32 (C, 2 rx, R, D), channels [re rx.., im rx..].

    ``out``: an existing contiguous float32 (C, 2 rx, R, D) tensor to write into.
    """
    if cube.ndim != 5 or cube.shape[-1] != 2:
        raise ModelError(f"cube shape {cube.shape!r} is not (chirp, rx, range, doppler, 2)")
    c, rx, r, d, _ = cube.shape
    if out is None:
        out = torch.empty((c, 2 * rx, r, d), dtype=torch.float32)
    elif (
        tuple(out.shape) != (c, 2 * rx, r, d)
        or out.dtype != torch.float32
        or not out.is_contiguous()
    ):
        raise ModelError(
            f"out must be a contiguous float32 tensor of shape {(c, 2 * rx, r, d)!r}, got "
            f"{out.dtype} {tuple(out.shape)!r}"
        )
    src = np.ascontiguousarray(cube).reshape(c, rx, r * d * 2)
    _split_re_im(src, out.numpy().reshape(c, 2, rx, r * d))
    return out


@numba.njit(cache=True, nogil=True)
def _split_re_im(cube: np.ndarray, planes: np.ndarray) -> None:
    """(C, rx, 2 n) interleaved re/im values -> float32 (C, 2, rx, n) re and im planes.

    One pass over the cube: 0.25 ms for a 1.6 MB reference cube against 0.6 ms for the
    two strided numpy casts it replaces (the re/im interleave is the innermost axis),
    measured on the 2-core build machine.
    """
    for a in range(planes.shape[0]):
        for b in range(planes.shape[2]):
            src = cube[a, b]
            re = planes[a, 0, b]
            im = planes[a, 1, b]
            for k in range(planes.shape[3]):
                re[k] = src[2 * k]
                im[k] = src[2 * k + 1]


def labels_to_targets(state: np.ndarray) -> dict[str, torch.Tensor]:
    """uint8 label states (H, W) -> ``target`` (state == 3, float32), ``sup`` (state >= 2),
    ``unknown`` (state == 1)."""
    s = torch.from_numpy(np.ascontiguousarray(state, dtype=np.uint8))
    return {"target": (s == 3).float(), "sup": s >= 2, "unknown": s == 1}


_ALIGN = 64  # bytes: each tensor of a batch block starts on a cache line


def _batch_buffers(
    specs: dict[str, tuple[tuple[int, ...], torch.dtype]],
) -> dict[str, torch.Tensor]:
    """Uninitialised tensors of the given shapes and dtypes, views of one block of memory.

    In a DataLoader worker the block is shared memory, as ``default_collate`` allocates
    its output, so sending the batch copies nothing.  One block per batch rather than
    one per tensor because every shared-memory storage costs an allocation in the
    worker and a file descriptor and a mapping in the main process: measured 0.7 ms of
    worker and 0.25 ms of main-process CPU less per frame (batch 4, reference cubes).
    """
    offsets, total = {}, 0
    for key, (shape, dtype) in specs.items():
        total = -(-total // _ALIGN) * _ALIGN
        offsets[key] = total
        total += math.prod(shape) * dtype.itemsize
    if get_worker_info() is None:
        block = torch.empty(total, dtype=torch.uint8)
    else:
        storage = torch.UntypedStorage._new_shared(total, device="cpu")
        block = torch.empty(0, dtype=torch.uint8).set_(storage)
    return {
        key: block[offsets[key] : offsets[key] + math.prod(shape) * dtype.itemsize]
        .view(dtype)
        .view(shape)
        for key, (shape, dtype) in specs.items()
    }


class RdBevFrames(Dataset):
    """Frames of ``split`` of the dataset at ``location`` with labels at ``res_m``.

    ``labels=False`` gives the cubes only (for prediction on data without labels).  Raises
    :class:`~rdbev_data.errors.ModelError` for an empty split and
    :class:`~rdbev_data.errors.LabelError` when a sequence has no labels at ``res_m``.
    """

    def __init__(
        self,
        location: str | Path,
        split: str | None,
        res_m: float,
        *,
        labels: bool = True,
        storage_options: dict[str, Any] | None = None,
    ) -> None:
        from ..store import open_dataset

        self.location = str(location)
        self.split = split
        self.grid: GridSpec = grid_for_res(res_m)
        self.res_key = format_res(self.grid.res_m)
        self.with_labels = labels
        self.storage_options = storage_options
        dataset = open_dataset(location, storage_options=storage_options)
        self.dataset_id: str = str(dataset.record.get("dataset_id", ""))
        self.rig: RigConfig = dataset.rig
        infos = [s for s in dataset.sequences(split) if s.n_frames > 0]
        if not infos:
            raise EmptySplitError(
                f"{self.location}: split {split!r} has no frames; choose a split that holds "
                "sequences (see `rdbev info`)"
            )
        if labels:
            self._check_labels(dataset, [s.id for s in infos])
        self.sequence_ids: list[str] = [s.id for s in infos]
        self.sequence_frames: list[int] = [int(s.n_frames) for s in infos]
        self._starts = np.concatenate([[0], np.cumsum(self.sequence_frames)]).astype(np.int64)
        self._pid: int | None = None
        self._dataset: Any = None
        self._readers: dict[str, Any] = {}
        self._labels: dict[str, Any] = {}

    def _check_labels(self, dataset: Any, seq_ids: list[str]) -> None:
        if self.res_key not in dataset.label_resolutions():
            raise LabelError(
                f"{self.location}: no labels at resolution {self.res_key!r} (has "
                f"{dataset.label_resolutions()!r}); run `rdbev labels {self.location} --res "
                f"{self.res_key}` first"
            )
        for seq_id in seq_ids:
            seq = dataset.sequence(seq_id)
            shape = tuple(seq.labels(self.res_key).shape)
            want = (seq.n_frames, *self.grid.shape)
            if shape != want:
                raise LabelError(
                    f"{self.location}: sequence {seq_id!r} labels at {self.res_key!r} have "
                    f"shape {shape!r}, expected {want!r}; rebuild them with `rdbev labels`"
                )

    @property
    def cube_shape(self) -> tuple[int, int, int, int, int]:
        return self.rig.radar.cube_shape

    def __len__(self) -> int:
        return int(self._starts[-1])

    def locate(self, index: int) -> tuple[str, int]:
        """(sequence id, frame index in that sequence) of item ``index``."""
        if not 0 <= index < len(self):
            raise IndexError(f"frame {index!r} out of range 0..{len(self) - 1}")
        k = int(np.searchsorted(self._starts, index, side="right")) - 1
        return self.sequence_ids[k], int(index - self._starts[k])

    def sequence_range(self, seq_id: str) -> range:
        """Item indices of one sequence, in frame order."""
        k = self.sequence_ids.index(seq_id)
        return range(int(self._starts[k]), int(self._starts[k + 1]))

    def _reader(self, seq_id: str) -> Any:
        if self._pid != os.getpid():
            from ..store import open_dataset

            self._readers, self._labels = {}, {}
            self._dataset = open_dataset(self.location, storage_options=self.storage_options)
            self._pid = os.getpid()
        reader = self._readers.get(seq_id)
        if reader is None:
            reader = self._readers[seq_id] = self._dataset.sequence(seq_id)
        return reader

    def __getitem__(self, index: int | Sequence[int]) -> dict[str, torch.Tensor]:
        """One frame, or with a list of indices the batch of them (tensors with a leading
        batch axis), read straight into the batch buffers: what :func:`batch_loader`
        uses, one copy per frame instead of a copy per item plus the collate copy."""
        if isinstance(index, int | np.integer):
            batch = self._read([int(index)])
            return {key: value[0] for key, value in batch.items()}
        return self._read([int(i) for i in index])

    def _read(self, indices: list[int]) -> dict[str, torch.Tensor]:
        n = len(indices)
        c, rx, r, d, _ = self.cube_shape
        specs = {"rd": ((n, c, 2 * rx, r, d), torch.float32), "index": ((n,), torch.int64)}
        if self.with_labels:
            grid = (n, *self.grid.shape)
            specs.update(target=(grid, torch.float32), sup=(grid, torch.bool))
            specs.update(unknown=(grid, torch.bool))
        out = _batch_buffers(specs)
        out["index"].copy_(torch.tensor(indices, dtype=torch.int64))
        for b, index in enumerate(indices):
            seq_id, frame = self.locate(index)
            reader = self._reader(seq_id)
            cube = np.asarray(reader.cube(frame))
            if cube.shape != self.cube_shape:
                raise ModelError(
                    f"{self.location}: sequence {seq_id!r} frame {frame}: cube shape "
                    f"{cube.shape!r} differs from the rig's {self.cube_shape!r}"
                )
            cube_to_input(cube, out["rd"][b])
            if self.with_labels:
                labels = self._labels.get(seq_id)
                if labels is None:
                    labels = self._labels[seq_id] = reader.labels(self.res_key)
                state = torch.from_numpy(np.asarray(labels[frame], dtype=np.uint8))
                out["target"][b].copy_(state == 3)
                torch.ge(state, 2, out=out["sup"][b])
                torch.eq(state, 1, out=out["unknown"][b])
        return out

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.update(_pid=None, _dataset=None, _readers={}, _labels={})
        return state


def loader_workers_arg(where: str, loader_workers: int, workers: int | None = None) -> int:
    """The DataLoader process count ``loader_workers`` given to function ``where``,
    checked (>= 0).  ``workers`` is its old name there, still accepted until
    :data:`WORKERS_REMOVED_IN` with a :class:`DeprecationWarning` (``workers`` means task
    processes everywhere else); giving both is an error."""
    if workers is not None:
        if loader_workers:
            raise ModelError(
                f"{where}: workers = {workers!r} is the old name of loader_workers = "
                f"{loader_workers!r}; give loader_workers only"
            )
        warnings.warn(
            f"{where}(workers=...) is deprecated for DataLoader processes; use "
            f"loader_workers=... (workers= is removed in {WORKERS_REMOVED_IN})",
            DeprecationWarning,
            stacklevel=3,  # the caller of ``where``
        )
        loader_workers = workers
    if isinstance(loader_workers, bool) or not isinstance(loader_workers, int):
        raise ModelError(f"loader_workers = {loader_workers!r} must be an integer >= 0")
    if loader_workers < 0:
        raise ModelError(f"loader_workers = {loader_workers!r} must be >= 0")
    return loader_workers


def batch_loader(
    frames: RdBevFrames,
    batch_size: int,
    *,
    sampler: Sampler[int] | None = None,
    loader_workers: int = 0,
    pin_memory: bool = False,
    worker_init_fn: Any = None,
    generator: torch.Generator | None = None,
    workers: int | None = None,
) -> DataLoader:
    """A DataLoader yielding batches of ``frames`` (dicts of batched tensors), in
    ``sampler`` order (default: dataset order), the last batch possibly smaller.

    Each batch is read by one ``frames[indices]`` call straight into its (in
    ``loader_workers`` DataLoader processes: shared-memory) buffers.  Those processes
    decode with one blosc thread each; then ``worker_init_fn(worker_id)`` runs.
    ``workers`` is the deprecated name of ``loader_workers``.
    """
    loader_workers = loader_workers_arg("batch_loader", loader_workers, workers)
    order = sampler if sampler is not None else range(len(frames))
    return _Loader(
        frames,
        sampler=BatchSampler(order, batch_size, drop_last=False),  # type: ignore[arg-type]
        batch_size=None,
        num_workers=loader_workers,
        pin_memory=pin_memory,
        persistent_workers=loader_workers > 0,
        worker_init_fn=functools.partial(_init_worker, worker_init_fn),
        generator=generator,
    )


class _Loader(DataLoader):
    """A DataLoader whose workers' RdbevErrors come out as raised (see the module
    docstring): torch rebuilds them in the main process from the worker's formatted
    traceback, the original message being its last line."""

    def __iter__(self) -> Iterator[Any]:  # type: ignore[override]
        batches = super().__iter__()
        while True:
            try:
                batch = next(batches)
            except StopIteration:
                return
            except RdbevError as exc:
                raise _unwrapped(exc) from None
            yield batch


def _unwrapped(exc: RdbevError) -> RdbevError:
    text = str(exc)
    if not (text.startswith("Caught ") and "DataLoader worker" in text):
        return exc
    last = text.rstrip().splitlines()[-1]
    name = f"{type(exc).__module__}.{type(exc).__qualname__}: "
    message = last[len(name) :] if last.startswith(name) else last
    try:
        return type(exc)(message)
    except TypeError:  # a subclass with other constructor arguments
        return RdbevError(message)


def _init_worker(user_init: Any, worker_id: int) -> None:
    # numcodecs' blosc decodes with a thread per core when called from a process's main
    # thread, as in a worker: with a worker per core that oversubscribes the cores.  One
    # thread decoded a reference cube in 0.66 ms against 0.81 ms with two (2 cores).
    numcodecs.blosc.use_threads = False
    if user_init is not None:
        user_init(worker_id)
