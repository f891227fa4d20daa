"""The reference RD-to-BEV model of the paper: data, network, loss, training, prediction.

torch is optional (extra ``torch``).  This package imports it lazily: the configs
(:class:`ModelConfig`, :class:`TrainConfig`, presets) and :class:`StreamingAP` work
without it; any other name raises :class:`~rdbev_data.errors.ModelError` with the
install hint when torch is missing.

Typical use::

    from rdbev_data.model import predict, train
    result = train("data.zarr", "runs/ab", res_m=0.5, preset="tiny", epochs=5)
    predict("runs/ab", "data.zarr", "val", out="preds/ab.zarr")
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ..errors import ModelError

if TYPE_CHECKING:
    from ._ablation import apply_input_ablation
    from ._augment import mirror_batch, mirror_check
    from ._checkpoint import (
        CHECKPOINT_NAME,
        Checkpoint,
        checkpoint_path,
        file_sha256,
        load_checkpoint,
        save_checkpoint,
    )
    from ._config import (
        AMP_MODES,
        AUGMENTS,
        CHIRP_MODES,
        INPUT_NORMS,
        PRESETS,
        RD_ABLATIONS,
        ModelConfig,
        TrainConfig,
        grid_for_res,
        model_config,
    )
    from ._data import (
        EmptySplitError,
        RdBevFrames,
        batch_loader,
        cube_to_input,
        labels_to_targets,
    )
    from ._loss import masked_focal_loss
    from ._metrics import StreamingAP
    from ._network import NORM_EPS, RdBevNet, build_model, count_parameters, normalize_rd
    from ._predict import predict
    from ._train import TrainResult, resolve_amp, resolve_device, train

__all__ = [
    "AMP_MODES",
    "AUGMENTS",
    "CHECKPOINT_NAME",
    "CHIRP_MODES",
    "INPUT_NORMS",
    "NORM_EPS",
    "PRESETS",
    "RD_ABLATIONS",
    "TORCH_MISSING",
    "Checkpoint",
    "EmptySplitError",
    "ModelConfig",
    "RdBevFrames",
    "RdBevNet",
    "StreamingAP",
    "TrainConfig",
    "TrainResult",
    "apply_input_ablation",
    "batch_loader",
    "build_model",
    "checkpoint_path",
    "count_parameters",
    "cube_to_input",
    "file_sha256",
    "grid_for_res",
    "labels_to_targets",
    "load_checkpoint",
    "masked_focal_loss",
    "mirror_batch",
    "mirror_check",
    "model_config",
    "normalize_rd",
    "predict",
    "require_torch",
    "resolve_amp",
    "resolve_device",
    "save_checkpoint",
    "train",
]

TORCH_MISSING = "the model needs the torch extra: pip install 'rdbev-data[torch]'"

# name -> private module; modules marked False import without torch.
_LOCATIONS: dict[str, tuple[str, bool]] = {
    **{
        n: ("_config", False)
        for n in (
            "AMP_MODES",
            "AUGMENTS",
            "CHIRP_MODES",
            "INPUT_NORMS",
            "PRESETS",
            "RD_ABLATIONS",
            "ModelConfig",
            "TrainConfig",
            "grid_for_res",
            "model_config",
        )
    },
    "StreamingAP": ("_metrics", False),
    "apply_input_ablation": ("_ablation", True),
    "mirror_batch": ("_augment", True),
    "mirror_check": ("_augment", True),
    **{
        n: ("_checkpoint", True)
        for n in (
            "CHECKPOINT_NAME",
            "Checkpoint",
            "EmptySplitError",
            "checkpoint_path",
            "file_sha256",
            "load_checkpoint",
            "save_checkpoint",
        )
    },
    **{
        n: ("_data", True)
        for n in (
            "EmptySplitError",
            "RdBevFrames",
            "batch_loader",
            "cube_to_input",
            "labels_to_targets",
        )
    },
    "masked_focal_loss": ("_loss", True),
    **{
        n: ("_network", True)
        for n in ("NORM_EPS", "RdBevNet", "build_model", "count_parameters", "normalize_rd")
    },
    "predict": ("_predict", True),
    **{n: ("_train", True) for n in ("TrainResult", "resolve_amp", "resolve_device", "train")},
}


def require_torch() -> Any:
    """Import and return torch, or raise :class:`ModelError` with the install hint."""
    try:
        return importlib.import_module("torch")
    except ImportError:
        raise ModelError(TORCH_MISSING) from None


def __getattr__(name: str) -> Any:
    location = _LOCATIONS.get(name)
    if location is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module_name, needs_torch = location
    if needs_torch:
        require_torch()
    module = importlib.import_module(f"{__name__}.{module_name}")
    value = getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
