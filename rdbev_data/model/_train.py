"""Training of the reference model (paper: Training Setup).

AdamW, cosine learning-rate decay per step from ``lr`` to 0 over all epochs, masked
sigmoid focal loss over M_sup, validation AP on the "val" split after every epoch.
Runs are reproducible: ``seed`` fixes the weights (torch), numpy, the shuffling (one
generator reseeded from (seed, epoch) at each epoch, so a resumed run draws the same
order as an uninterrupted one) and the loader workers.  After each epoch
``RUN_DIR/checkpoint.pt`` (see :mod:`._checkpoint`) and ``RUN_DIR/history.json`` are
rewritten atomically; ``resume=True`` continues from the last completed epoch.
"""

from __future__ import annotations

import json
import math
import os
import random
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, RandomSampler

from .. import __version__
from ..errors import ModelError
from ._augment import mirror_batch, mirror_check
from ._checkpoint import CHECKPOINT_NAME, load_checkpoint, save_checkpoint
from ._config import DEFAULT_INPUT_NORM, ModelConfig, TrainConfig, model_config
from ._data import EmptySplitError, RdBevFrames, batch_loader, loader_workers_arg
from ._loss import masked_focal_loss
from ._metrics import StreamingAP
from ._network import build_model, count_parameters
from ._progress import StepProgress

HISTORY_NAME = "history.json"


@dataclass
class TrainResult:
    """What :func:`train` did: ``history`` holds one record per completed epoch
    (epoch, train_loss, val_loss, val_ap, lr, steps, time_s)."""

    run_dir: Path
    checkpoint: Path
    epochs_done: int
    start_epoch: int
    history: list[dict[str, Any]]
    n_parameters: int
    device: str
    amp: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "run_dir": str(self.run_dir),
            "checkpoint": str(self.checkpoint),
            "epochs_done": self.epochs_done,
            "start_epoch": self.start_epoch,
            "n_parameters": self.n_parameters,
            "device": self.device,
            "amp": self.amp,
            "history": self.history,
        }


@dataclass(frozen=True)
class _Net:
    """A model on ``device``, run under autocast to ``amp_dtype`` (None: float32)."""

    model: torch.nn.Module
    config: ModelConfig
    device: torch.device
    amp_dtype: torch.dtype | None

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """float32 logits (B, H, W) of the input batch ``x`` (moved to the device)."""
        with torch.autocast(
            device_type=self.device.type,
            dtype=self.amp_dtype or torch.float32,
            enabled=self.amp_dtype is not None,
        ):
            return self.model(x.to(self.device, non_blocking=True)).float()


def resolve_device(name: str | torch.device = "auto") -> torch.device:
    """ "auto" -> CUDA when available, else CPU; "cuda" without CUDA is an error."""
    text = str(name)
    if text == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if text not in ("cpu", "cuda") and not text.startswith("cuda:"):
        raise ModelError(f"device {text!r} is not one of 'auto', 'cpu', 'cuda'")
    if text.startswith("cuda") and not torch.cuda.is_available():
        raise ModelError(
            f"device {text!r} requested but CUDA is not available; use --device cpu or auto"
        )
    return torch.device(text)


def resolve_amp(amp: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype for ``amp`` on ``device`` (None: full float32).

    "auto": bf16 on CUDA devices that support it, else fp16; none on CPU.  AMP is used on
    CUDA only; asking for "bf16"/"fp16" on the CPU is an error.
    """
    if amp == "none" or (amp == "auto" and device.type != "cuda"):
        return None
    if device.type != "cuda":
        raise ModelError(
            f"amp {amp!r} runs on CUDA only; use --amp none (or auto) on {device.type!r}"
        )
    if amp == "auto":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    return {"bf16": torch.bfloat16, "fp16": torch.float16}[amp]


def _seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def _seed_worker(_worker_id: int) -> None:
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)
    random.seed(seed)


def _epoch_seed(seed: int, epoch: int) -> int:
    return (seed * 1_000_003 + epoch) % 2**63


def _loader(
    dataset: RdBevFrames,
    batch_size: int,
    loader_workers: int,
    device: torch.device,
    sampler: Any = None,
    seed: int = 0,
) -> DataLoader:
    return batch_loader(
        dataset,
        batch_size,
        sampler=sampler,
        loader_workers=loader_workers,
        pin_memory=device.type == "cuda",
        worker_init_fn=_seed_worker,
        generator=torch.Generator().manual_seed(seed),
    )


def _resolve_settings(
    resume_from: dict[str, Any] | None,
    given_model: dict[str, Any],
    given_train: dict[str, Any],
    base_train: TrainConfig | None,
) -> tuple[dict[str, Any], TrainConfig]:
    """Model settings and train config: defaults + given (fresh run) or the checkpoint's,
    which given values must match (resume)."""
    model_defaults: dict[str, Any] = {
        "res_m": 0.5,
        "preset": "default",
        "lift": "polar",
        "chirps": "AB",
        "rd_ablation": "none",
        "input_norm": None,  # the lift's own (DEFAULT_INPUT_NORM)
    }
    if resume_from is None:
        settings = {k: (v if v is not None else model_defaults[k]) for k, v in given_model.items()}
        if settings["input_norm"] is None:
            settings["input_norm"] = DEFAULT_INPUT_NORM[str(settings["lift"])]
        base = base_train or TrainConfig()
        overrides = {k: v for k, v in given_train.items() if v is not None}
        return settings, replace(base, **overrides)
    stored_model, stored_train = resume_from["model"], resume_from["train"]
    mismatches = []
    for key, value in given_model.items():
        if value is not None and value != stored_model[key]:
            mismatches.append(f"{key} {value!r} (run has {stored_model[key]!r})")
    for key, value in given_train.items():
        if value is not None and value != getattr(stored_train, key):
            mismatches.append(f"{key} {value!r} (run has {getattr(stored_train, key)!r})")
    if base_train is not None and base_train != stored_train:
        mismatches.append(f"train config {base_train!r} (run has {stored_train!r})")
    if mismatches:
        raise ModelError(
            "--resume continues the run as it was started; these differ: "
            + "; ".join(mismatches)
            + ". Drop them or start a new run with another -o"
        )
    return dict(stored_model), stored_train


def train(
    dataset: str | Path,
    run_dir: str | Path,
    *,
    res_m: float | None = None,
    preset: str | None = None,
    lift: str | None = None,
    chirps: str | None = None,
    rd_ablation: str | None = None,
    input_norm: str | None = None,
    epochs: int | None = None,
    batch_size: int | None = None,
    lr: float | None = None,
    seed: int | None = None,
    amp: str | None = None,
    augment: str | None = None,
    config: TrainConfig | None = None,
    device: str = "auto",
    loader_workers: int = 0,
    resume: bool = False,
    progress: bool = True,
    storage_options: dict[str, Any] | None = None,
    workers: int | None = None,
) -> TrainResult:
    """Train the model on the "train" split of ``dataset`` (labels at ``res_m``) into ``run_dir``.

    Unset options take the defaults (0.5 m, preset "default", the polar lift, chirps "AB",
    no RD ablation, the lift's input normalisation: "frame" for the polar lift, the
    paper's per-cell "rms" for the learned one, and the paper's :class:`TrainConfig`), or
    with ``resume=True`` the run's own settings, which any option given must then match.
    ``chirps`` is any selection of the dataset's chirp labels (``"AB"``, ``"A,C"``).  ``config`` is a base :class:`TrainConfig`
    that ``epochs``, ``batch_size``, ``lr``, ``seed``, ``amp`` and ``augment`` override.
    Validation uses the "val" split when it has frames (else val_ap is None).
    ``loader_workers`` DataLoader processes read the frames (0: this process);
    ``workers`` is its deprecated name (from 0.3 it will mean task processes, as in
    :func:`~rdbev_data.model.predict`).
    """
    loader_workers = loader_workers_arg("train", loader_workers, workers)
    run_dir = Path(run_dir)
    ckpt_file = run_dir / CHECKPOINT_NAME
    resume_from: dict[str, Any] | None = None
    ckpt = None
    if resume:
        ckpt = load_checkpoint(ckpt_file)
        mc = ckpt.model_config
        resume_from = {
            "model": {
                "res_m": mc.grid.res_m,
                "preset": mc.preset,
                "lift": mc.lift,
                "chirps": mc.chirps,
                "rd_ablation": mc.rd_ablation,
                "input_norm": mc.input_norm,
            },
            "train": ckpt.train_config,
        }
    elif ckpt_file.exists():
        raise ModelError(
            f"{ckpt_file} already exists; pass --resume to continue that run or choose another -o"
        )
    given_model = {
        "res_m": res_m,
        "preset": preset,
        "lift": lift,
        "chirps": chirps,
        "rd_ablation": rd_ablation,
        "input_norm": input_norm,
    }
    given_train = {
        "epochs": epochs,
        "batch_size": batch_size,
        "lr": lr,
        "seed": seed,
        "amp": amp,
        "augment": augment,
    }
    settings, tcfg = _resolve_settings(resume_from, given_model, given_train, config)
    dev = resolve_device(device)
    amp_dtype = resolve_amp(tcfg.amp, dev)

    train_set = RdBevFrames(dataset, "train", settings["res_m"], storage_options=storage_options)
    val_set = _optional_split(dataset, "val", settings["res_m"], storage_options)
    radar = train_set.rig.radar
    if ckpt is not None and ckpt.dataset_id != train_set.dataset_id:
        raise ModelError(
            f"{ckpt_file} was trained on dataset {ckpt.dataset_id!r}, but {dataset} is "
            f"{train_set.dataset_id!r}; resume on the same dataset"
        )
    try:
        mcfg = model_config(
            settings["preset"],
            lift=settings["lift"],
            res_m=settings["res_m"],
            chirps=settings["chirps"],
            rd_ablation=settings["rd_ablation"],
            input_norm=settings["input_norm"],
            radar=radar,
        )
    except ModelError as exc:
        raise ModelError(f"{dataset}: {exc}") from None
    if ckpt is not None and ckpt.model_config != mcfg:
        raise ModelError(
            f"{ckpt_file}: its model config differs from this dataset's (input shape, chirps "
            "or radar geometry); resume on the dataset it was trained on"
        )
    if tcfg.augment == "mirror":
        why = mirror_check(train_set.rig, mcfg.grid)
        if why is not None:
            raise ModelError(
                f"{dataset}: --augment mirror needs a radar looking straight ahead from the "
                f"centre line of a symmetric grid, but {why}; train with --augment none"
            )

    _seed_everything(tcfg.seed)
    model = build_model(mcfg).to(dev)
    optimizer = torch.optim.AdamW(model.parameters(), lr=tcfg.lr, weight_decay=tcfg.weight_decay)
    steps_per_epoch = math.ceil(len(train_set) / tcfg.batch_size)
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(
        optimizer, T_max=tcfg.epochs * steps_per_epoch, eta_min=0.0
    )
    use_scaler = amp_dtype == torch.float16
    scaler = torch.amp.GradScaler(dev.type, enabled=use_scaler) if use_scaler else None
    history: list[dict[str, Any]] = []
    start_epoch, global_step = 0, 0
    if ckpt is not None:
        data = ckpt.data
        model.load_state_dict(data["model_state"])
        optimizer.load_state_dict(data["optimizer_state"])
        scheduler.load_state_dict(data["scheduler_state"])
        if scaler is not None and data.get("scaler_state"):
            scaler.load_state_dict(data["scaler_state"])
        start_epoch, global_step = ckpt.epoch, int(data.get("global_step", 0))
        history = [dict(h) for h in data.get("history", [])][:start_epoch]
    if dev.type == "cuda":
        torch.backends.cudnn.benchmark = True

    run_dir.mkdir(parents=True, exist_ok=True)
    shuffle_gen = torch.Generator()
    augment_gen = torch.Generator()
    train_loader = _loader(
        train_set,
        tcfg.batch_size,
        loader_workers,
        dev,
        RandomSampler(train_set, generator=shuffle_gen),
        tcfg.seed,
    )
    val_loader = (
        _loader(val_set, tcfg.batch_size, loader_workers, dev) if val_set is not None else None
    )
    net = _Net(model, mcfg, dev, amp_dtype)
    n_params = count_parameters(model)
    amp_name = "none" if amp_dtype is None else str(amp_dtype).removeprefix("torch.")
    run_info = {
        "dataset_id": train_set.dataset_id,
        "dataset": str(dataset),
        "res": mcfg.res_key,
        "model_config": mcfg.to_dict(),
        "train_config": tcfg.to_dict(),
        "n_parameters": n_params,
        "device": str(dev),
        "amp": amp_name,
    }
    with StepProgress(progress) as bar:
        for epoch in range(start_epoch, tcfg.epochs):
            t0 = time.perf_counter()
            shuffle_gen.manual_seed(_epoch_seed(tcfg.seed, epoch))
            augment_gen.manual_seed(_epoch_seed(tcfg.seed + 1, epoch))
            bar.start(f"epoch {epoch + 1}/{tcfg.epochs}", steps_per_epoch)
            model.train()
            losses = []
            for batch in train_loader:
                if tcfg.augment == "mirror":
                    batch = _mirrored(batch, augment_gen, mcfg.n_rx)
                loss = _train_step(net, batch, optimizer, scaler, tcfg)
                if not math.isfinite(loss):
                    raise ModelError(
                        f"loss became {loss!r} at epoch {epoch + 1} step {global_step + 1}; "
                        "lower --lr or train without AMP (--amp none)"
                    )
                scheduler.step()
                global_step += 1
                losses.append(loss)
                bar.advance(f"loss {loss:.4f}")
            record: dict[str, Any] = {
                "epoch": epoch + 1,
                "train_loss": float(np.mean(losses)),
                "lr": float(optimizer.param_groups[0]["lr"]),
                "steps": len(losses),
            }
            if val_loader is not None:
                record.update(evaluate(net, val_loader, tcfg))
            else:
                record.update(val_loss=None, val_ap=None)
            record["time_s"] = round(time.perf_counter() - t0, 3)
            history.append(record)
            ap = record["val_ap"]
            bar.finish(
                f"loss {record['train_loss']:.4f}  val AP " + ("n/a" if ap is None else f"{ap:.4f}")
            )
            save_checkpoint(
                ckpt_file,
                {
                    "toolkit_version": __version__,
                    "model_config": mcfg.to_dict(),
                    "train_config": tcfg.to_dict(),
                    "dataset": {
                        "dataset_id": train_set.dataset_id,
                        "location": str(dataset),
                        "split": "train",
                    },
                    "res": mcfg.res_key,
                    "epoch": epoch + 1,
                    "global_step": global_step,
                    "model_state": model.state_dict(),
                    "optimizer_state": optimizer.state_dict(),
                    "scheduler_state": scheduler.state_dict(),
                    "scaler_state": scaler.state_dict() if scaler is not None else {},
                    "history": history,
                },
            )
            _write_json(run_dir / HISTORY_NAME, {**run_info, "epochs": history})
    if start_epoch >= tcfg.epochs:
        _write_json(run_dir / HISTORY_NAME, {**run_info, "epochs": history})
    return TrainResult(
        run_dir=run_dir,
        checkpoint=ckpt_file,
        epochs_done=len(history),
        start_epoch=start_epoch,
        history=history,
        n_parameters=n_params,
        device=str(dev),
        amp=amp_name,
    )


def _optional_split(
    dataset: str | Path, split: str, res_m: float, storage_options: dict[str, Any] | None
) -> RdBevFrames | None:
    try:
        return RdBevFrames(dataset, split, res_m, storage_options=storage_options)
    except EmptySplitError:
        return None


def _mirrored(
    batch: dict[str, torch.Tensor], gen: torch.Generator, n_rx: int
) -> dict[str, torch.Tensor]:
    """The batch with each sample mirrored (see ._augment) with probability 1/2."""
    flip = torch.rand(batch["rd"].shape[0], generator=gen) < 0.5
    labels = {k: v for k, v in batch.items() if k != "rd"}
    x, labels = mirror_batch(batch["rd"], labels, flip, n_rx)
    return {"rd": x, **labels}


def _train_step(
    net: _Net,
    batch: dict[str, torch.Tensor],
    optimizer: torch.optim.Optimizer,
    scaler: Any,
    tcfg: TrainConfig,
) -> float:
    model = net.model
    logits = net.logits(batch["rd"])
    target = batch["target"].to(net.device, non_blocking=True)
    sup = batch["sup"].to(net.device, non_blocking=True)
    loss = masked_focal_loss(logits, target, sup, tcfg.focal_alpha, tcfg.focal_gamma)
    optimizer.zero_grad(set_to_none=True)
    if scaler is not None:
        scaler.scale(loss).backward()
        if tcfg.grad_clip is not None:
            scaler.unscale_(optimizer)
            torch.nn.utils.clip_grad_norm_(model.parameters(), tcfg.grad_clip)
        scaler.step(optimizer)
        scaler.update()
    else:
        loss.backward()
        if tcfg.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(model.parameters(), tcfg.grad_clip)
        optimizer.step()
    return float(loss.detach())


@torch.no_grad()
def evaluate(net: _Net, loader: DataLoader, tcfg: TrainConfig) -> dict[str, Any]:
    """Validation focal loss (sum over all M_sup cells / their count) and AP over M_sup
    (float16 probabilities, as the predictions store keeps them)."""
    net.model.eval()
    ap = StreamingAP()
    loss_sum, n_cells = 0.0, 0
    for batch in loader:
        logits = net.logits(batch["rd"])
        target = batch["target"].to(net.device)
        sup = batch["sup"].to(net.device)
        cells = int(sup.sum())
        loss_sum += (
            float(masked_focal_loss(logits, target, sup, tcfg.focal_alpha, tcfg.focal_gamma))
            * cells
        )
        n_cells += cells
        probs = torch.sigmoid(logits).to(torch.float16).cpu().numpy()
        ap.update(probs, batch["target"].numpy() > 0.5, batch["sup"].numpy())
    return {"val_loss": loss_sum / n_cells if n_cells else None, "val_ap": ap.compute()}


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)
