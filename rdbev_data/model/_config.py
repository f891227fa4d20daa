"""Configurations of the reference model and its training (no torch needed).

:class:`ModelConfig` fixes the network (preset widths, input ablations, input shape and
BEV grid) and is stored in every checkpoint as a plain dict, so a checkpoint alone
rebuilds its network.  :class:`TrainConfig` holds the optimisation settings of the
paper (AdamW, lr 1e-4, cosine decay, 50 epochs, batch 4).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from ..config import GridSpec, format_res
from ..errors import ModelError

__all__ = [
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
]

CHIRP_MODES = ("A", "B", "AB")
RD_ABLATIONS = ("none", "doppler", "range")
INPUT_NORMS = ("rms", "frame", "log")
AMP_MODES = ("auto", "none", "bf16", "fp16")
# Training-time augmentation (see ._augment): "mirror" = the lateral mirror, each sample
# with probability 1/2.
AUGMENTS = ("none", "mirror")

# How both presets reach the BEV grid: the RD encoder halves Doppler at every stage but
# range only twice (200 gates -> 50, about 1.2 m each), a dense per-range-row projection
# gives 16 features at each of the W / 4 lateral BEV positions (where what the channels
# say about the angle can be placed), and the decoder starts at (H, W) / 4.  The widths below
# were chosen with it; ModelConfig's own defaults (range halved at every stage, a
# bilinear resize, the decoder from an eighth) are the first design, kept so that its
# checkpoints still load.
_PROJECTION: dict[str, Any] = {
    "range_strides": (2, 2, 1, 1, 1),
    "projection_channels": 16,
    "bev_start_div": 4,
}

# Channel widths per preset.  "default" gives about 3.2M trainable parameters (the
# paper's model size, pinned by a test); "tiny" about 0.35M, to train on a CPU in minutes.
PRESETS: dict[str, dict[str, Any]] = {
    "default": {
        "mix_channels": 32,
        "feature_channels": 32,
        "fused_channels": 48,
        "encoder_channels": (48, 96, 128, 192),
        "latent_channels": 224,
        "decoder_channels": (160, 128, 64, 32),
        "refine_blocks": 2,
        **_PROJECTION,
    },
    "tiny": {
        "mix_channels": 8,
        "feature_channels": 8,
        "fused_channels": 12,
        "encoder_channels": (16, 24, 32, 48),
        "latent_channels": 64,
        "decoder_channels": (48, 32, 16, 8),
        "refine_blocks": 1,
        **_PROJECTION,
    },
}


def grid_for_res(res_m: float) -> GridSpec:
    """The paper's BEV grid (x 0..60 m, y -38..38 m) at ``res_m`` metres per cell."""
    try:
        return GridSpec(res_m=float(res_m))
    except (TypeError, ValueError) as exc:
        raise ModelError(
            f"resolution {res_m!r} is invalid ({exc}); use e.g. 0.5, 0.4 or 0.35"
        ) from None


@dataclass(frozen=True)
class ModelConfig:
    """Everything that fixes the network: preset widths, input ablations, shapes, grid.

    ``chirps``: "A" (first stored chirp only), "B" (second only) or "AB" (both); the
    absent chirp is zeroed, the architecture is unchanged.  ``rd_ablation``: "none",
    "doppler" (mean over Doppler broadcast back) or "range" (mean over range broadcast
    back).  ``input_norm``: "rms" (the paper: each RD cell divided by its RMS amplitude
    across receive antennas, which keeps phases and relative amplitudes across antennas
    but removes the cell's strength) or "frame" (each chirp of a frame divided by its RMS
    over all cells and antennas, which keeps the relative strength of cells as well) or
    "log" (the paper's per-cell form, then each cell scaled by the log of its strength
    against the chirp's mean: phases as with "rms", strength on a compressed scale).
    ``range_strides``: the range stride (1 or 2) of each RD encoder stage and of the
    latent (Doppler is halved at every one); ``projection_channels``: 0 for a bilinear
    resize of the RD latent onto the BEV grid, P > 0 for a dense per-range-row map of all
    channels and Doppler columns to P channels at each lateral BEV position;
    ``bev_start_div``: the decoder starts at (H, W) / bev_start_div and doubles per stage
    (never past (H, W)).  The presets set these (see ``_PROJECTION``); the defaults here
    are the first design, which old checkpoints were trained with.
    ``n_chirps, n_rx, n_range, n_doppler`` give the stored cube shape the model
    reads; ``grid`` the BEV grid it writes (``grid.shape`` = output (H, W)).
    """

    preset: str = "default"
    chirps: str = "AB"
    rd_ablation: str = "none"
    input_norm: str = "rms"
    n_chirps: int = 2
    n_rx: int = 8
    n_range: int = 200
    n_doppler: int = 128
    mix_channels: int = 32
    feature_channels: int = 32
    fused_channels: int = 48
    encoder_channels: tuple[int, ...] = (48, 96, 128, 192)
    latent_channels: int = 256
    decoder_channels: tuple[int, ...] = (160, 128, 64, 32)
    refine_blocks: int = 2
    range_strides: tuple[int, ...] = (2, 2, 2, 2, 2)
    projection_channels: int = 0
    bev_start_div: int = 8
    grid: GridSpec = field(default_factory=GridSpec)

    def __post_init__(self) -> None:
        _choice("preset", self.preset, tuple(PRESETS) + ("custom",))
        _choice("chirps", self.chirps, CHIRP_MODES)
        _choice("rd_ablation", self.rd_ablation, RD_ABLATIONS)
        _choice("input_norm", self.input_norm, INPUT_NORMS)
        if self.n_chirps != 2:
            raise ModelError(
                f"n_chirps = {self.n_chirps!r}: the model reads the two chirps of the A/B "
                "waveform; the dataset's cubes must have 2 chirps"
            )
        for name in (
            "n_rx",
            "n_range",
            "n_doppler",
            "mix_channels",
            "feature_channels",
            "fused_channels",
            "latent_channels",
        ):
            if int(getattr(self, name)) <= 0:
                raise ModelError(f"{name} = {getattr(self, name)!r} must be > 0")
        if not self.encoder_channels or min(self.encoder_channels) <= 0:
            raise ModelError(
                f"encoder_channels = {self.encoder_channels!r} must be positive widths"
            )
        if not self.decoder_channels or min(self.decoder_channels) <= 0:
            raise ModelError(
                f"decoder_channels = {self.decoder_channels!r} must be positive widths"
            )
        if self.refine_blocks < 0:
            raise ModelError(f"refine_blocks = {self.refine_blocks!r} must be >= 0")
        if len(self.range_strides) != len(self.encoder_channels) + 1 or not set(
            self.range_strides
        ) <= {1, 2}:
            raise ModelError(
                f"range_strides = {self.range_strides!r} must give 1 or 2 for each of the "
                f"{len(self.encoder_channels)} encoder stages and the latent"
            )
        if self.projection_channels < 0:
            raise ModelError(
                f"projection_channels = {self.projection_channels!r} must be >= 0 (0: resize)"
            )
        if self.bev_start_div < 1 or self.bev_start_div & (self.bev_start_div - 1):
            raise ModelError(f"bev_start_div = {self.bev_start_div!r} must be a power of 2")

    @property
    def res_key(self) -> str:
        return format_res(self.grid.res_m)

    @property
    def input_shape(self) -> tuple[int, int, int, int]:
        """Shape of one input frame as the model reads it: (chirp, 2 n_rx, range, doppler)."""
        return (self.n_chirps, 2 * self.n_rx, self.n_range, self.n_doppler)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists, numbers, strings) for checkpoints and JSON."""
        out = dataclasses.asdict(self)
        out["encoder_channels"] = list(self.encoder_channels)
        out["decoder_channels"] = list(self.decoder_channels)
        out["range_strides"] = list(self.range_strides)
        out["grid"] = dataclasses.asdict(self.grid)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ModelError(f"model config has unknown key(s) {unknown!r}; known: {sorted(known)}")
        kwargs = dict(data)
        try:
            if "grid" in kwargs:
                kwargs["grid"] = GridSpec(**kwargs["grid"])
            for key in ("encoder_channels", "decoder_channels", "range_strides"):
                if key in kwargs:
                    kwargs[key] = tuple(int(v) for v in kwargs[key])
            return cls(**kwargs)
        except (TypeError, ValueError) as exc:
            if isinstance(exc, ModelError):
                raise
            raise ModelError(f"model config {data!r} is invalid: {exc}") from None


def model_config(
    preset: str = "default",
    *,
    res_m: float = 0.5,
    chirps: str = "AB",
    rd_ablation: str = "none",
    input_norm: str = "rms",
    n_rx: int = 8,
    n_range: int = 200,
    n_doppler: int = 128,
) -> ModelConfig:
    """The :class:`ModelConfig` of a preset ("default" or "tiny") for a resolution."""
    _choice("preset", preset, tuple(PRESETS))
    return ModelConfig(
        preset=preset,
        chirps=chirps,
        rd_ablation=rd_ablation,
        input_norm=input_norm,
        n_rx=n_rx,
        n_range=n_range,
        n_doppler=n_doppler,
        grid=grid_for_res(res_m),
        **PRESETS[preset],
    )


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings; defaults are the paper's (Training Setup).

    AdamW (``lr``, ``weight_decay``), learning rate decayed per step by a cosine from
    ``lr`` to 0 over ``epochs`` epochs, ``batch_size`` frames per step, masked sigmoid
    focal loss with ``focal_alpha`` and ``focal_gamma``.  ``seed`` fixes weight init,
    shuffling and loader workers.  ``amp``: "auto" (bf16 where CUDA supports it, else
    fp16; nothing on CPU), "none", "bf16" or "fp16" (CUDA only).  ``augment``: "none"
    (the paper) or "mirror" (each training sample mirrored about the forward axis with
    probability 1/2: conjugated RD cube, labels flipped in y; see ``._augment``).
    """

    epochs: int = 50
    batch_size: int = 4
    lr: float = 1e-4
    weight_decay: float = 1e-2
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
    seed: int = 0
    amp: str = "auto"
    grad_clip: float | None = None
    augment: str = "none"

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ModelError(f"epochs = {self.epochs!r} must be >= 1")
        if self.batch_size < 1:
            raise ModelError(f"batch_size = {self.batch_size!r} must be >= 1")
        if not self.lr > 0:
            raise ModelError(f"lr = {self.lr!r} must be > 0")
        if self.weight_decay < 0:
            raise ModelError(f"weight_decay = {self.weight_decay!r} must be >= 0")
        if not 0 <= self.focal_alpha <= 1:
            raise ModelError(f"focal_alpha = {self.focal_alpha!r} must be in [0, 1]")
        if self.focal_gamma < 0:
            raise ModelError(f"focal_gamma = {self.focal_gamma!r} must be >= 0")
        _choice("amp", self.amp, AMP_MODES)
        _choice("augment", self.augment, AUGMENTS)
        if self.grad_clip is not None and not self.grad_clip > 0:
            raise ModelError(f"grad_clip = {self.grad_clip!r} must be > 0 or None")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ModelError(f"train config has unknown key(s) {unknown!r}; known: {sorted(known)}")
        try:
            return cls(**data)
        except TypeError as exc:
            raise ModelError(f"train config {data!r} is invalid: {exc}") from None


def _choice(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ModelError(f"{name} = {value!r} is not one of {', '.join(map(repr, allowed))}")
