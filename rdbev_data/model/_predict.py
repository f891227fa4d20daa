"""Prediction: a trained run -> predictions store (sigmoid probabilities, float16).

The store is written by :class:`rdbev_data.eval.PredictionWriter`, one sequence per task
(:mod:`rdbev_data.parallel`: in this process, ``workers`` local processes or a Dask
cluster), each streamed frame by frame, with the producer record
``{"kind": "model", "checkpoint_sha256": ..., "config": {...}}`` where config holds the
model and train configs, the resolution, the epoch and the training dataset's id.

A task in another process loads the checkpoint itself, on its own device, and checks
that the file still has the SHA-256 the record names.  Every sequence is batched on its
own, in this process too, so a run gives the same numbers however it is spread.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from ..errors import ModelError
from ._checkpoint import Checkpoint, file_sha256, load_checkpoint
from ._config import ModelConfig
from ._data import RdBevFrames, loader_workers_arg
from ._network import build_model
from ._progress import StepProgress
from ._train import _loader, _Net, resolve_amp, resolve_device

if TYPE_CHECKING:
    from ..eval.predictions import SequenceTarget


@dataclass(frozen=True)
class _PredictJob:
    """What every sequence task of one run shares (picklable; paths absolute)."""

    checkpoint: str
    checkpoint_sha256: str
    dataset: str
    split: str | None
    storage_options: dict[str, Any] | None
    device: str
    amp: str
    batch_size: int
    loader_workers: int


def predict(
    run_dir: str | Path,
    dataset_location: str | Path,
    split: str | None = "val",
    *,
    out: str | Path,
    device: str = "auto",
    batch_size: int = 8,
    loader_workers: int = 0,
    workers: int = 1,
    scheduler: str | None = None,
    amp: str = "none",
    overwrite: bool = False,
    progress: bool = True,
    storage_options: dict[str, Any] | None = None,
) -> Path:
    """Write the probabilities of the run's model for ``split`` (None: all) to ``out``.

    ``run_dir`` is a run folder (holding checkpoint.pt) or a checkpoint file.  Labels are
    not needed.  The dataset's cubes must have the shape the model was trained on.
    Sequences are predicted by ``workers`` local processes or the Dask cluster at
    ``scheduler`` (or ``DASK_SCHEDULER_ADDRESS``), one task each, every task reading
    with ``loader_workers`` DataLoader processes; with a cluster, the checkpoint, the
    dataset and ``out`` must be at the same paths on its workers.  Returns the path of
    the predictions store.
    """
    from ..eval import PredictionWriter
    from ..parallel import DaskExecutor, make_executor
    from ..store import open_dataset

    if batch_size < 1:
        raise ModelError(f"batch_size = {batch_size!r} must be >= 1")
    loader_workers = loader_workers_arg("predict", loader_workers)
    ckpt = load_checkpoint(run_dir)
    mcfg = ckpt.model_config
    frames = RdBevFrames(
        dataset_location, split, mcfg.grid.res_m, labels=False, storage_options=storage_options
    )
    want = (mcfg.n_chirps, mcfg.n_rx, mcfg.n_range, mcfg.n_doppler, 2)
    if tuple(frames.cube_shape) != want:
        raise ModelError(
            f"{dataset_location}: cubes have shape {tuple(frames.cube_shape)!r}, but the model in "
            f"{ckpt.path} was trained on {want!r}"
        )
    sha = file_sha256(ckpt.path)
    producer = {
        "kind": "model",
        # The table row: the paper's "Ours", with the preset, input and checkpoint.
        "name": _row_name(mcfg, sha),
        "checkpoint_sha256": sha,
        "config": {
            "model": mcfg.to_dict(),
            "train": ckpt.train_config.to_dict(),
            "res": mcfg.res_key,
            "epoch": ckpt.epoch,
            "train_dataset_id": ckpt.dataset_id,
        },
    }
    dataset = open_dataset(dataset_location, storage_options=storage_options)
    location = dataset.location
    job = _PredictJob(
        checkpoint=str(ckpt.path.absolute()),
        checkpoint_sha256=sha,
        dataset=location if "://" in location else os.path.abspath(location),
        split=split,
        storage_options=storage_options,
        device=device,
        amp=amp,
        batch_size=batch_size,
        loader_workers=loader_workers,
    )
    executor = make_executor(min(workers, len(frames.sequence_ids)), scheduler)
    try:
        net: _Net | None = None
        if executor.name == "serial":
            net = _load_net(job, ckpt)
        elif not isinstance(executor, DaskExecutor):
            # Local tasks resolve the same device: fail here, before the store is made.
            resolve_amp(amp, resolve_device(device))
        batches = {
            seq_id: math.ceil(n / batch_size)
            for seq_id, n in zip(frames.sequence_ids, frames.sequence_frames, strict=True)
        }
        with (
            StepProgress(progress) as bar,
            PredictionWriter(
                out, dataset, mcfg.grid, producer, dtype="float16", overwrite=overwrite
            ) as writer,
        ):
            bar.start(f"predict {split or 'all'}", sum(batches.values()))
            targets = [writer.target(seq_id) for seq_id in frames.sequence_ids]
            if net is not None:
                for target in targets:
                    _write_sequence(net, frames, target, job, bar)
                    writer.mark_written(target.seq_id)
            else:
                tasks = [(job, target) for target in targets]
                for target, _ in zip(targets, executor.map(_predict_sequence, tasks), strict=True):
                    writer.mark_written(target.seq_id)
                    for _ in range(batches[target.seq_id]):
                        bar.advance()
    finally:
        executor.close()
    return Path(out)


def _predict_sequence(job: _PredictJob, target: SequenceTarget) -> int:
    """Predict one sequence into its group of the store (a task: it loads the checkpoint
    on its own device and owns that sequence's group); returns its frame count."""
    net = _load_net(job)
    frames = RdBevFrames(
        job.dataset,
        job.split,
        net.config.grid.res_m,
        labels=False,
        storage_options=job.storage_options,
    )
    with StepProgress(False) as bar:
        return _write_sequence(net, frames, target, job, bar)


def _load_net(job: _PredictJob, ckpt: Checkpoint | None = None) -> _Net:
    """The checkpoint's model in eval mode on the job's device (``ckpt``: already loaded
    by this process; else read from the file, which must still hash as the job says)."""
    if ckpt is None:
        sha = file_sha256(job.checkpoint)
        if sha != job.checkpoint_sha256:
            raise ModelError(
                f"{job.checkpoint}: the checkpoint changed during prediction (SHA-256 "
                f"{sha[:8]}, the run started with {job.checkpoint_sha256[:8]}); predict again"
            )
        ckpt = load_checkpoint(job.checkpoint)
    dev = resolve_device(job.device)
    amp_dtype = resolve_amp(job.amp, dev)
    model = build_model(ckpt.model_config)
    try:
        model.load_state_dict(ckpt.data["model_state"])
    except (RuntimeError, KeyError) as exc:
        first = str(exc).strip().splitlines()[0]
        raise ModelError(
            f"{ckpt.path}: weights do not fit the stored model config ({first})"
        ) from None
    model.to(dev).eval()
    return _Net(model, ckpt.model_config, dev, amp_dtype)


def _write_sequence(
    net: _Net, frames: RdBevFrames, target: SequenceTarget, job: _PredictJob, bar: StepProgress
) -> int:
    from ..eval.predictions import write_sequence_group

    loader = _loader(
        frames,
        job.batch_size,
        job.loader_workers,
        net.device,
        sampler=frames.sequence_range(target.seq_id),
    )
    return write_sequence_group(target, _frame_probs(net, loader, bar))


@torch.no_grad()
def _frame_probs(net: _Net, loader: Any, bar: StepProgress) -> Iterator[np.ndarray]:
    """float16 (H, W) probabilities per frame, in loader order."""
    for batch in loader:
        yield from torch.sigmoid(net.logits(batch["rd"])).to(torch.float16).cpu().numpy()
        bar.advance()


def _row_name(mcfg: ModelConfig, sha: str) -> str:
    """``RD-BEV tiny, polar lift, chirps AB (936652b3)``; an RD ablation is named too."""
    ablation = "" if mcfg.rd_ablation == "none" else f", RD {mcfg.rd_ablation}"
    return f"RD-BEV {mcfg.preset}, {mcfg.lift} lift, chirps {mcfg.chirps}{ablation} ({sha[:8]})"
