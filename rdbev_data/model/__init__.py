"""The reference RD-to-BEV model: data, networks, loss, training, prediction.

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
from typing import Any

from ..errors import ModelError

TORCH_MISSING = "the model needs the torch extra: pip install 'rdbev-data[torch]'"

# The one table of this package's public names: private module -> (needs torch, names).
# The private modules keep no ``__all__`` of their own: this is the list.
_MODULES: dict[str, tuple[bool, tuple[str, ...]]] = {
    "_config": (
        False,
        (
            "AMP_MODES",
            "AUGMENTS",
            "CHIRP_MODES",
            "DEFAULT_INPUT_NORM",
            "INPUT_NORMS",
            "LIFTS",
            "PRESETS",
            "RD_ABLATIONS",
            "ModelConfig",
            "RadarGeometry",
            "TrainConfig",
            "grid_for_res",
            "model_config",
        ),
    ),
    "_metrics": (False, ("StreamingAP",)),
    "_ablation": (True, ("apply_input_ablation",)),
    "_augment": (True, ("mirror_batch", "mirror_check")),
    "_checkpoint": (
        True,
        (
            "CHECKPOINT_NAME",
            "Checkpoint",
            "checkpoint_path",
            "file_sha256",
            "load_checkpoint",
            "save_checkpoint",
        ),
    ),
    "_data": (
        True,
        ("EmptySplitError", "RdBevFrames", "batch_loader", "cube_to_input", "labels_to_targets"),
    ),
    "_loss": (True, ("masked_focal_loss",)),
    "_network": (
        True,
        ("NORM_EPS", "LearnedLiftNet", "build_model", "count_parameters", "normalize_rd"),
    ),
    "_polar": (True, ("PolarLiftNet", "beam_angles_deg")),
    "_predict": (True, ("predict",)),
    "_train": (True, ("TrainResult", "resolve_amp", "resolve_device", "train")),
}
_LOCATIONS = {
    name: (module, torch) for module, (torch, names) in _MODULES.items() for name in names
}

__all__ = sorted([*_LOCATIONS, "TORCH_MISSING", "require_torch"])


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
