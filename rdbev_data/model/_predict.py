"""Prediction: a trained run -> predictions store (sigmoid probabilities, float16).

The store is written by :class:`rdbev_data.eval.PredictionWriter`, one sequence at a time
and streamed frame by frame, with the producer record
``{"kind": "model", "checkpoint_sha256": ..., "config": {...}}`` where config holds the
model and train configs, the resolution, the epoch and the training dataset's id.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import ModelError
from ._checkpoint import file_sha256, load_checkpoint
from ._data import RdBevFrames
from ._network import build_model
from ._progress import StepProgress
from ._train import _loader, resolve_amp, resolve_device

__all__ = ["predict"]


def predict(
    run_dir: str | Path,
    dataset_location: str | Path,
    split: str | None = "val",
    *,
    out: str | Path,
    device: str = "auto",
    batch_size: int = 8,
    workers: int = 0,
    amp: str = "none",
    overwrite: bool = False,
    progress: bool = True,
    storage_options: dict[str, Any] | None = None,
) -> Path:
    """Write the probabilities of the run's model for ``split`` (None: all) to ``out``.

    ``run_dir`` is a run folder (holding checkpoint.pt) or a checkpoint file.  Labels are
    not needed.  The dataset's cubes must have the shape the model was trained on.
    Returns the path of the predictions store.
    """
    from ..eval import PredictionWriter
    from ..store import open_dataset

    if batch_size < 1:
        raise ModelError(f"batch_size = {batch_size!r} must be >= 1")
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
    dev = resolve_device(device)
    amp_dtype = resolve_amp(amp, dev)
    model = build_model(mcfg)
    try:
        model.load_state_dict(ckpt.data["model_state"])
    except (RuntimeError, KeyError) as exc:
        first = str(exc).strip().splitlines()[0]
        raise ModelError(
            f"{ckpt.path}: weights do not fit the stored model config ({first})"
        ) from None
    model.to(dev).eval()
    sha = file_sha256(ckpt.path)
    producer = {
        "kind": "model",
        # The table row: the paper's "Ours", with the preset, input and checkpoint.
        "name": f"RD-BEV {mcfg.preset} {mcfg.chirps}/{mcfg.rd_ablation} ({sha[:8]})",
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
    loader = _loader(frames, batch_size, workers, dev)
    out = Path(out)
    with StepProgress(progress) as bar:
        bar.start(f"predict {split or 'all'}", len(loader))
        stream = _frame_probs(model, loader, frames, dev, amp_dtype, bar)
        with PredictionWriter(
            out, dataset, mcfg.grid, producer, dtype="float16", overwrite=overwrite
        ) as writer:
            for seq_id, group in itertools.groupby(stream, key=lambda item: item[0]):
                writer.write_sequence(seq_id, (probs for _, probs in group))
    return out


@torch.no_grad()
def _frame_probs(
    model: torch.nn.Module,
    loader: Any,
    frames: RdBevFrames,
    dev: torch.device,
    amp_dtype: torch.dtype | None,
    bar: StepProgress,
) -> Iterator[tuple[str, np.ndarray]]:
    """(sequence id, float16 (H, W) probabilities) per frame, in dataset order."""
    for batch in loader:
        x = batch["rd"].to(dev, non_blocking=True)
        with torch.autocast(
            device_type=dev.type, dtype=amp_dtype or torch.float32, enabled=amp_dtype is not None
        ):
            logits = model(x).float()
        probs = torch.sigmoid(logits).to(torch.float16).cpu().numpy()
        for index, p in zip(batch["index"].tolist(), probs, strict=True):
            yield frames.locate(int(index))[0], p
        bar.advance()
