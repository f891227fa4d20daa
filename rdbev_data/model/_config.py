"""Configurations of the reference model and its training (no torch needed).

:class:`ModelConfig` fixes the network (lift, preset widths, input ablations, the rig's
chirps and array geometry, input shape and BEV grid) and is stored in every checkpoint as
a plain dict, so a checkpoint alone rebuilds its network.  :class:`TrainConfig` holds the
optimisation settings of the paper (AdamW, lr 1e-4, cosine decay, 50 epochs, batch 4).

Two lifts from the RD cube to the BEV grid (``ModelConfig.lift``):

- ``"polar"`` (the default): a rx-mixing layer initialised with the rig's steering
  vectors forms per-RD-cell beams at ``n_azimuth`` angles, a learned Doppler reduction and
  a small range x azimuth CNN follow, and every BEV cell samples those features at its own
  range and azimuth from the radar's pose; a BEV encoder-decoder then refines.
  See :mod:`._polar`.
- ``"learned"`` (the paper's fully learned projection): rx mixing, per-chirp features,
  an RD encoder and a convolutional projection onto the BEV grid that learns the whole
  RD-to-BEV mapping.  See :mod:`._network`.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any

from ..config import GridSpec, RadarConfig, format_res, parse_chirps
from ..errors import ConfigError, ModelError

# The chirp selections of the paper's A/B waveform; any comma-separated subset of the
# rig's chirp labels ("A,C") is accepted too (:func:`rdbev_data.config.parse_chirps`).
CHIRP_MODES = ("A", "B", "AB")
RD_ABLATIONS = ("none", "doppler", "range")
INPUT_NORMS = ("rms", "frame", "log")
LIFTS = ("polar", "learned")
AMP_MODES = ("auto", "none", "bf16", "fp16")
# Training-time augmentation (see ._augment): "mirror" = the lateral mirror, each sample
# with probability 1/2.
AUGMENTS = ("none", "mirror")

# The input normalisation each lift is built for.  The polar lift beamforms before any
# nonlinearity, which needs the cells' relative strengths ("frame"); the paper's per-cell
# "rms" would give a noise cell the same beam power as a target.
DEFAULT_INPUT_NORM = {"polar": "frame", "learned": "rms"}

# Channel widths per preset and lift (the ModelConfig fields each lift's preset sets).
# "default" is the paper's model size (about 3.2M trainable parameters, pinned by a test
# for both lifts); "tiny", which trains on a CPU in minutes, is ModelConfig's own defaults
# of those fields (PRESETS below the class).  The learned lift's RD encoder halves
# Doppler at every stage but range only twice (200 gates -> 50 rows of about 1.2 m), and
# a dense per-range-row projection gives ``projection_channels`` features at each of the
# W / 4 lateral positions.
_DEFAULT_PRESET: dict[str, dict[str, Any]] = {
    "polar": {
        "n_azimuth": 48,
        "doppler_features": 8,
        "polar_channels": (64, 128, 160),
        "bev_channels": (64, 176, 288),
        "bev_full_convs": 2,
    },
    "learned": {
        "mix_channels": 32,
        "feature_channels": 32,
        "fused_channels": 48,
        "encoder_channels": (48, 96, 128, 192),
        "latent_channels": 224,
        "decoder_channels": (160, 128, 64, 32),
        "refine_blocks": 2,
        "range_strides": (2, 2, 1, 1, 1),
        "projection_channels": 16,
        "bev_start_div": 4,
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
class RadarGeometry:
    """What the polar lift needs of the rig's radar: its pose in the LiDAR frame (x, y in
    metres, yaw and HFOV in degrees), the range gate (metres), the carrier (Hz), the rx
    positions along the radar's y axis (metres) and the optional per-rx calibration (see
    :class:`~rdbev_data.config.RadarConfig`)."""

    x_m: float = 1.2
    y_m: float = 0.0
    yaw_deg: float = 0.0
    hfov_deg: float = 64.0
    range_gate_m: float = 0.33
    carrier_hz: float = RadarConfig.carrier_hz
    rx_positions_m: tuple[float, ...] = RadarConfig.rx_positions_m
    rx_gain: tuple[float, ...] = ()
    rx_phase_deg: tuple[float, ...] = ()

    @classmethod
    def from_radar(cls, radar: RadarConfig) -> RadarGeometry:
        return cls(**{f.name: getattr(radar, f.name) for f in dataclasses.fields(cls)})

    def radar(self) -> RadarConfig:
        """A :class:`RadarConfig` with this geometry (other fields at their defaults)."""
        try:
            return RadarConfig(
                n_rx=len(self.rx_positions_m),
                **{f.name: getattr(self, f.name) for f in dataclasses.fields(self)},
            )
        except ValueError as exc:
            raise ModelError(f"model radar geometry is invalid: {exc}") from None


@dataclass(frozen=True)
class ModelConfig:
    """Everything that fixes the network: lift, preset widths, ablations, shapes, grid.

    ``lift``: "polar" or "learned" (module docstring).  ``chirps``: the chirps fed to the
    model, a selection of ``chirp_labels`` (:func:`~rdbev_data.config.parse_chirps`:
    "A", "B", "AB", "A,C");
    the learned lift zeroes the others and keeps its architecture (the paper's ablation),
    the polar lift reads only the selected ones.  ``rd_ablation``: "none", "doppler" (mean
    over Doppler broadcast back) or "range" (mean over range broadcast back).
    ``input_norm``: "rms" (the paper: each RD cell divided by its RMS amplitude across
    receive antennas, which keeps phases and relative amplitudes across antennas but
    removes the cell's strength), "frame" (each chirp of a frame divided by its RMS over
    all cells and antennas, which keeps the relative strength of cells as well) or "log"
    (the paper's per-cell form, then each cell scaled by the log of its strength against
    the chirp's mean).  ``n_rx, n_range, n_doppler`` give the stored cube shape;
    ``geometry`` the radar's pose and array; ``grid`` the BEV grid it writes
    (``grid.shape`` = output (H, W)).

    Polar lift: ``n_azimuth`` beams uniform in azimuth over +-``azimuth_span_deg`` / 2,
    ``learn_mixing`` (the beams start as the steering vectors and are trained, or stay
    fixed), ``doppler_features`` learned projections of each beam's log power over
    Doppler (beside its mean and maximum), ``polar_channels`` the widths of the range x
    azimuth CNN, ``bev_channels`` the BEV encoder-decoder widths at full, half and quarter
    resolution and ``bev_full_convs`` its convolutions at full resolution.

    Learned lift: ``mix_channels`` (Rx -> K), ``feature_channels``, ``fused_channels``,
    ``encoder_channels`` with ``range_strides`` (1 or 2 per stage and for the latent;
    Doppler is halved at every one), ``latent_channels``, ``projection_channels`` (0: a
    bilinear resize of the RD latent onto the BEV grid; P > 0: a dense per-range-row map
    of all channels and Doppler columns to P channels at each lateral BEV position),
    ``bev_start_div`` (the decoder starts at (H, W) / bev_start_div), ``decoder_channels``
    and ``refine_blocks``.
    """

    preset: str = "tiny"
    lift: str = "polar"
    chirps: str = "AB"
    chirp_labels: tuple[str, ...] = ("A", "B")
    rd_ablation: str = "none"
    input_norm: str = "frame"
    n_rx: int = 8
    n_range: int = 200
    n_doppler: int = 128
    grid: GridSpec = field(default_factory=GridSpec)
    geometry: RadarGeometry = field(default_factory=RadarGeometry)
    # polar lift
    n_azimuth: int = 32
    azimuth_span_deg: float = 80.0
    learn_mixing: bool = True
    doppler_features: int = 4
    polar_channels: tuple[int, ...] = (24, 24, 24)
    bev_channels: tuple[int, ...] = (12, 24, 48)
    bev_full_convs: int = 1
    # learned lift (the paper's)
    mix_channels: int = 8
    feature_channels: int = 8
    fused_channels: int = 12
    encoder_channels: tuple[int, ...] = (16, 24, 32, 48)
    latent_channels: int = 64
    decoder_channels: tuple[int, ...] = (48, 32, 16, 8)
    refine_blocks: int = 1
    range_strides: tuple[int, ...] = (2, 2, 1, 1, 1)
    projection_channels: int = 16
    bev_start_div: int = 4

    def __post_init__(self) -> None:
        _choice("preset", self.preset, tuple(PRESETS) + ("custom",))
        _choice("lift", self.lift, LIFTS)
        _choice("rd_ablation", self.rd_ablation, RD_ABLATIONS)
        _choice("input_norm", self.input_norm, INPUT_NORMS)
        try:
            parse_chirps(self.chirps, self.chirp_labels)
        except ConfigError as exc:
            raise ModelError(str(exc)) from None
        for name in (
            "n_rx",
            "n_range",
            "n_doppler",
            "n_azimuth",
            "mix_channels",
            "feature_channels",
            "fused_channels",
            "latent_channels",
            "bev_full_convs",
        ):
            if int(getattr(self, name)) <= 0:
                raise ModelError(f"{name} = {getattr(self, name)!r} must be > 0")
        if self.doppler_features < 0:
            raise ModelError(f"doppler_features = {self.doppler_features!r} must be >= 0")
        if not 0 < self.azimuth_span_deg < 180:
            raise ModelError(f"azimuth_span_deg = {self.azimuth_span_deg!r} must be in (0, 180)")
        if len(self.geometry.rx_positions_m) != self.n_rx:
            raise ModelError(
                f"the radar geometry has {len(self.geometry.rx_positions_m)} rx positions "
                f"but the cubes have {self.n_rx} rx; set radar.rx_positions_m in the rig"
            )
        for name, count in (("polar_channels", None), ("bev_channels", 3)):
            widths = getattr(self, name)
            if not widths or min(widths) <= 0 or (count is not None and len(widths) != count):
                need = f"{count} positive widths" if count else "positive widths"
                raise ModelError(f"{name} = {widths!r} must be {need}")
        for name in ("encoder_channels", "decoder_channels"):
            widths = getattr(self, name)
            if not widths or min(widths) <= 0:
                raise ModelError(f"{name} = {widths!r} must be positive widths")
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
    def n_chirps(self) -> int:
        """Chirps per stored cube (the rig's)."""
        return len(self.chirp_labels)

    @property
    def chirp_indices(self) -> tuple[int, ...]:
        """Indices of the chirps fed to the model."""
        return parse_chirps(self.chirps, self.chirp_labels)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists, numbers, strings) for checkpoints and JSON."""
        return _plain(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        """The config of a ``to_dict`` result; field types come from the type hints."""
        if "lift" not in data:
            raise ModelError(
                "the model config has no 'lift': the checkpoint was written by rdbev 0.1 "
                "before the polar lift; train the model again with this version"
            )
        return _from_plain(cls, data, "model config")


_FIELD_DEFAULTS = {f.name: f.default for f in dataclasses.fields(ModelConfig)}
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "default": _DEFAULT_PRESET,
    "tiny": {
        lift: {name: _FIELD_DEFAULTS[name] for name in widths}
        for lift, widths in _DEFAULT_PRESET.items()
    },
}


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def _from_plain(cls: type, data: Any, what: str) -> Any:
    """Rebuild dataclass ``cls`` from plain JSON-like ``data`` using its type hints:
    nested dataclasses from dicts, tuples from lists; unknown keys are an error."""
    if not isinstance(data, dict):
        raise ModelError(f"{what} {data!r} is not a mapping")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ModelError(f"{what} has unknown key(s) {unknown!r}; known: {sorted(known)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    try:
        for key, value in data.items():
            kwargs[key] = _coerce(hints[key], value, f"{what} {key!r}")
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ModelError):
            raise
        raise ModelError(f"{what} {data!r} is invalid: {exc}") from None


def _coerce(hint: Any, value: Any, what: str) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if hint is GridSpec:
            return GridSpec(**value)
        return _from_plain(hint, value, what)
    if origin is tuple:
        args = typing.get_args(hint)
        inner = args[0] if args else Any
        return tuple(_coerce(inner, v, what) for v in value)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        return None if value is None else _coerce(options[0], value, what)
    if hint is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    return value


def model_config(
    preset: str = "tiny",
    *,
    lift: str = "polar",
    res_m: float = 0.5,
    chirps: str = "AB",
    rd_ablation: str = "none",
    input_norm: str | None = None,
    radar: RadarConfig | None = None,
) -> ModelConfig:
    """The :class:`ModelConfig` of a preset ("default" or "tiny") and lift for a
    resolution and a rig's radar (default: the reference rig).  ``input_norm`` None
    takes the lift's own (``DEFAULT_INPUT_NORM``)."""
    _choice("preset", preset, tuple(PRESETS))
    _choice("lift", lift, LIFTS)
    radar = radar or RadarConfig()
    return ModelConfig(
        preset=preset,
        lift=lift,
        chirps=chirps,
        chirp_labels=tuple(radar.chirp_labels),
        rd_ablation=rd_ablation,
        input_norm=input_norm or DEFAULT_INPUT_NORM[lift],
        n_rx=radar.n_rx,
        n_range=radar.n_range,
        n_doppler=radar.n_doppler,
        grid=grid_for_res(res_m),
        geometry=RadarGeometry.from_radar(radar),
        **PRESETS[preset][lift],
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
        return _from_plain(cls, data, "train config")


def _choice(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ModelError(f"{name} = {value!r} is not one of {', '.join(map(repr, allowed))}")
