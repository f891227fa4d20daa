"""Checkpoints: one plain dict per run, written with ``torch.save``, read with
``torch.load(..., weights_only=True)`` (tensors, numbers, strings, lists and dicts only;
no pickled objects, so a checkpoint from someone else cannot run code).

Keys: ``format`` ("rdbev-checkpoint"), ``version`` (1), ``toolkit_version``,
``model_config`` and ``train_config`` (plain dicts of :class:`ModelConfig` and
:class:`TrainConfig`), ``dataset`` ({"dataset_id", "location", "split"}), ``res``
(label resolution key, e.g. "0.5"), ``epoch`` (epochs completed), ``global_step``,
``model_state``, ``optimizer_state``, ``scheduler_state``, ``scaler_state`` and
``history`` (one dict of numbers per completed epoch).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from ..errors import ModelError
from ._config import ModelConfig, TrainConfig

CHECKPOINT_FORMAT = "rdbev-checkpoint"
CHECKPOINT_VERSION = 1
CHECKPOINT_NAME = "checkpoint.pt"
_REQUIRED = ("model_config", "train_config", "dataset", "res", "epoch", "model_state")


@dataclass
class Checkpoint:
    """A loaded checkpoint: the typed configs plus the raw dict (``data``)."""

    path: Path
    model_config: ModelConfig
    train_config: TrainConfig
    dataset_id: str
    epoch: int
    data: dict[str, Any]


def checkpoint_path(run: str | Path) -> Path:
    """``RUN_DIR/checkpoint.pt`` for a run folder, or ``run`` itself if it is a file."""
    p = Path(run)
    return p if p.is_file() else p / CHECKPOINT_NAME


def save_checkpoint(path: str | Path, data: dict[str, Any]) -> None:
    """Write ``data`` (format keys added) atomically: a crash never leaves half a file."""
    path = Path(path)
    payload = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **data}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_checkpoint(run: str | Path, map_location: str | torch.device = "cpu") -> Checkpoint:
    """Read a checkpoint (a run folder or the file); a bad file is a :class:`ModelError`."""
    path = checkpoint_path(run)
    if not path.is_file():
        raise ModelError(
            f"{path}: no checkpoint here; train first with `rdbev train ... -o {Path(run)}`"
        )
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many types for a corrupt or foreign file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelError(f"{path}: not a readable rdbev checkpoint ({first})") from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise ModelError(f"{path}: not an rdbev checkpoint (no format {CHECKPOINT_FORMAT!r})")
    if data.get("version") != CHECKPOINT_VERSION:
        raise ModelError(
            f"{path}: checkpoint version {data.get('version')!r} is not supported "
            f"(this toolkit reads version {CHECKPOINT_VERSION})"
        )
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise ModelError(f"{path}: checkpoint lacks {missing!r}; it is incomplete or corrupt")
    try:
        model_config = ModelConfig.from_dict(data["model_config"])
        train_config = TrainConfig.from_dict(data["train_config"])
    except ModelError as exc:
        raise ModelError(f"{path}: {exc}") from None
    return Checkpoint(
        path=path,
        model_config=model_config,
        train_config=train_config,
        dataset_id=str(data["dataset"].get("dataset_id", "")),
        epoch=int(data["epoch"]),
        data=data,
    )


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
