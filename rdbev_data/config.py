"""Typed rig description and stage configurations.

A rig file is TOML with the sections ``[radar]``, ``[lidar]`` and optionally
``[labels]``; every key is checked, unknown keys are an error.  With no rig file the
reference setup of the paper is used (:func:`default_rig`): a Smartmicro DRVEGRD 152
(6 TX x 8 RX, A/B chirps, 200 range gates of about 0.33 m, 128 Doppler bins, 64 deg
HFOV, 18 Hz) mounted below and ahead of a roof-mounted Velodyne Alpha Prime (10 Hz).

Frames: the LiDAR frame is x forward, y left, z up, origin at the LiDAR.  The radar
extrinsics give the radar origin and orientation in that frame (metres, degrees;
roll about x, pitch about y, yaw about z).  Antenna positions are metres along the
radar's own y axis (left).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from .errors import ConfigError

__all__ = [
    "GridSpec",
    "LabelConfig",
    "LidarConfig",
    "RadarConfig",
    "RigConfig",
    "SplitConfig",
    "SyncConfig",
    "default_rig",
    "load_rig",
    "parse_chirps",
    "rig_from_dict",
    "rig_to_dict",
    "rig_to_toml",
    "with_radar",
]

SPEED_OF_LIGHT_MPS = 299_792_458.0
_CARRIER_HZ = 76.5e9
_LAMBDA_M = SPEED_OF_LIGHT_MPS / _CARRIER_HZ
# Reference array: 8 rx at lambda/2 and 6 tx spaced by the rx aperture (8 lambda/2), the
# usual MIMO layout; chirp A fires TX 0 alone, chirp B fires TX 0..5 at once.
_RX_POSITIONS_M = tuple(round(i * _LAMBDA_M / 2, 9) for i in range(8))
_TX_POSITIONS_M = tuple(round(i * 8 * _LAMBDA_M / 2, 9) for i in range(6))


@dataclass(frozen=True)
class RadarConfig:
    """The radar of the rig: model, mounting in the LiDAR frame, waveform and stream.

    ``time_offset_ms`` is how much later the radar's stamps are than the LiDAR's for the
    same instant (link latency, a clock without sync); ingest subtracts it from every
    radar time before pairing, so the dataset's radar times are on the LiDAR's clock.
    ``rdbev calibrate`` estimates it.

    ``rx_gain`` and ``rx_phase_deg`` (one value per rx, or both empty for none) are the
    measured complex response ``rx_gain[n] * exp(j rx_phase_deg[n])`` of each receive
    chain; the beamformer (:mod:`rdbev_data.beamform`) folds it into its steering vectors.
    """

    model: str = "smartmicro-drvegrd-152"
    x_m: float = 1.2
    y_m: float = 0.0
    z_m: float = -1.3
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    hfov_deg: float = 64.0
    max_range_m: float = 65.0
    range_gate_m: float = 0.33
    doppler_bin_mps: float = 0.12
    chirp_labels: tuple[str, ...] = ("A", "B")
    n_rx: int = 8
    n_range: int = 200
    n_doppler: int = 128
    frame_rate_hz: float = 18.0
    carrier_hz: float = _CARRIER_HZ
    rx_positions_m: tuple[float, ...] = _RX_POSITIONS_M
    tx_positions_m: tuple[float, ...] = _TX_POSITIONS_M
    chirp_tx: tuple[tuple[int, ...], ...] = ((0,), (0, 1, 2, 3, 4, 5))
    # Per-rx complex response of the receive chains (amplitude, phase): empty = identity.
    rx_gain: tuple[float, ...] = ()
    rx_phase_deg: tuple[float, ...] = ()
    udp_ports: tuple[int, ...] = ()
    topics: tuple[str, ...] = ()
    payload_field: str = "payload"
    time_source: str = "receive"
    time_offset_ms: float = 0.0

    @property
    def time_offset_ns(self) -> int:
        """``time_offset_ms`` in integer nanoseconds."""
        return int(round(self.time_offset_ms * 1e6))

    @property
    def n_chirps(self) -> int:
        return len(self.chirp_labels)

    @property
    def wavelength_m(self) -> float:
        return SPEED_OF_LIGHT_MPS / self.carrier_hz

    @property
    def cube_shape(self) -> tuple[int, int, int, int, int]:
        """Stored cube shape (chirp, rx, range, doppler, 2)."""
        return (self.n_chirps, self.n_rx, self.n_range, self.n_doppler, 2)

    def __post_init__(self) -> None:
        _check(
            self.hfov_deg > 0 and self.hfov_deg <= 180,
            "radar.hfov_deg",
            self.hfov_deg,
            "in (0, 180]",
        )
        _check(self.range_gate_m > 0, "radar.range_gate_m", self.range_gate_m, "> 0")
        _check(self.doppler_bin_mps > 0, "radar.doppler_bin_mps", self.doppler_bin_mps, "> 0")
        _check(self.frame_rate_hz > 0, "radar.frame_rate_hz", self.frame_rate_hz, "> 0")
        _check(
            self.n_rx > 0 and self.n_range > 0 and self.n_doppler > 0,
            "radar.n_rx/n_range/n_doppler",
            (self.n_rx, self.n_range, self.n_doppler),
            "all > 0",
        )
        _check(len(self.chirp_labels) > 0, "radar.chirp_labels", self.chirp_labels, "non-empty")
        _check(
            len(self.rx_positions_m) == self.n_rx,
            "radar.rx_positions_m",
            self.rx_positions_m,
            f"{self.n_rx} values (one per rx)",
        )
        for key in ("rx_gain", "rx_phase_deg"):
            values = getattr(self, key)
            _check(
                len(values) in (0, self.n_rx) and all(math.isfinite(v) for v in values),
                f"radar.{key}",
                values,
                f"{self.n_rx} finite values (one per rx) or [] (no calibration)",
            )
        _check(all(g > 0 for g in self.rx_gain), "radar.rx_gain", self.rx_gain, "values > 0")
        _check(
            len(self.chirp_tx) == self.n_chirps,
            "radar.chirp_tx",
            self.chirp_tx,
            f"{self.n_chirps} lists (one per chirp label)",
        )
        for tx_list in self.chirp_tx:
            for tx in tx_list:
                _check(
                    0 <= tx < len(self.tx_positions_m),
                    "radar.chirp_tx",
                    self.chirp_tx,
                    f"indices into tx_positions_m (0..{len(self.tx_positions_m) - 1})",
                )
        _check(
            self.time_source in ("receive", "header"),
            "radar.time_source",
            self.time_source,
            "'receive' or 'header'",
        )
        _check(
            math.isfinite(self.time_offset_ms) and abs(self.time_offset_ms) <= 10_000.0,
            "radar.time_offset_ms",
            self.time_offset_ms,
            "a number of milliseconds within +-10000",
        )


@dataclass(frozen=True)
class LidarConfig:
    """The LiDAR of the rig; it defines the reference frame."""

    model: str = "velodyne-alpha-prime"
    height_m: float = 1.9
    frame_rate_hz: float = 10.0
    n_channels: int = 128
    elevation_min_deg: float = -25.0
    elevation_max_deg: float = 15.0
    azimuth_step_deg: float = 0.2
    max_range_m: float = 120.0
    topics: tuple[str, ...] = ()
    time_source: str = "receive"

    def __post_init__(self) -> None:
        _check(self.frame_rate_hz > 0, "lidar.frame_rate_hz", self.frame_rate_hz, "> 0")
        _check(
            self.time_source in ("receive", "header"),
            "lidar.time_source",
            self.time_source,
            "'receive' or 'header'",
        )


@dataclass(frozen=True)
class LabelConfig:
    """How labels are built (see ``docs/FORMAT.md``, "Label semantics").

    ``ground`` is ``"height"`` (points with z below ``ground_z_m`` in the LiDAR frame are
    ground, the paper's method) or ``"plane"`` (RANSAC plane fit, points within
    ``plane_distance_m`` of the plane are ground).  ``occluded_occupied_observed``: when
    true, occupied cells behind a ray's occluder still count as observed (they hold a
    LiDAR return, after all); when false (default, the paper's reading) only cells up to
    and including each ray's end cell are observed.
    """

    ground: str = "height"
    ground_z_m: float = -1.6
    plane_distance_m: float = 0.2
    bin_deg: float = 0.05
    occluded_occupied_observed: bool = False

    def __post_init__(self) -> None:
        _check(
            self.ground in ("height", "plane"), "labels.ground", self.ground, "'height' or 'plane'"
        )
        _check(0 < self.bin_deg <= 10, "labels.bin_deg", self.bin_deg, "in (0, 10]")
        _check(self.plane_distance_m > 0, "labels.plane_distance_m", self.plane_distance_m, "> 0")


@dataclass(frozen=True)
class GridSpec:
    """The BEV grid in the LiDAR frame.

    Row i covers x in [x_min + i res, x_min + (i+1) res); column j covers
    y in [y_min + j res, y_min + (j+1) res).  H = ceil((x_max - x_min) / res), so the
    grid covers the whole extent (0.5 m: 120 x 152, 0.4 m: 150 x 190, 0.35 m: 172 x 218).
    """

    res_m: float = 0.5
    x_min_m: float = 0.0
    x_max_m: float = 60.0
    y_min_m: float = -38.0
    y_max_m: float = 38.0

    def __post_init__(self) -> None:
        _check(self.res_m > 0, "grid.res_m", self.res_m, "> 0")
        _check(
            self.x_max_m > self.x_min_m and self.y_max_m > self.y_min_m,
            "grid extent",
            (self.x_min_m, self.x_max_m, self.y_min_m, self.y_max_m),
            "max > min",
        )

    @property
    def height(self) -> int:
        return math.ceil((self.x_max_m - self.x_min_m) / self.res_m - 1e-9)

    @property
    def width(self) -> int:
        return math.ceil((self.y_max_m - self.y_min_m) / self.res_m - 1e-9)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def key(self) -> str:
        """Name of the label group for this resolution, e.g. ``"0.35"``."""
        return format_res(self.res_m)

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "height": self.height, "width": self.width}


def format_res(res_m: float) -> str:
    """Canonical text of a resolution: 0.5 -> "0.5", 0.35 -> "0.35"."""
    text = f"{res_m:.4f}".rstrip("0").rstrip(".")
    return text if "." in text else text + ".0"


@dataclass(frozen=True)
class SyncConfig:
    """Radar-LiDAR pairing: nearest neighbour within ``max_offset_ms``, each frame once.

    ``max_offset_ms`` None means half a radar period.
    """

    max_offset_ms: float | None = None
    anchor: str = "lidar"
    time_source: str = "receive"

    def __post_init__(self) -> None:
        _check(self.anchor in ("lidar", "radar"), "sync.anchor", self.anchor, "'lidar' or 'radar'")
        _check(
            self.time_source in ("receive", "header"),
            "sync.time_source",
            self.time_source,
            "'receive' or 'header'",
        )
        if self.max_offset_ms is not None:
            _check(self.max_offset_ms > 0, "sync.max_offset_ms", self.max_offset_ms, "> 0")

    def max_offset_ns(self, radar: RadarConfig) -> int:
        ms = self.max_offset_ms if self.max_offset_ms is not None else 500.0 / radar.frame_rate_hz
        return int(round(ms * 1e6))


@dataclass(frozen=True)
class SplitConfig:
    """Sequence-level train/val split."""

    val_fraction: float = 0.3
    seed: int = 0
    gap_s: float = 1.0
    split_file: str | None = None

    def __post_init__(self) -> None:
        _check(
            0.0 <= self.val_fraction <= 1.0, "split.val_fraction", self.val_fraction, "in [0, 1]"
        )
        _check(self.gap_s > 0, "split.gap_s", self.gap_s, "> 0")


@dataclass(frozen=True)
class RigConfig:
    """The whole rig: radar, LiDAR and the label defaults that belong to it."""

    name: str = "rdbev-reference"
    radar: RadarConfig = field(default_factory=RadarConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)


def parse_chirps(spec: str | Sequence[str] | None, labels: Sequence[str]) -> tuple[int, ...]:
    """Chirp indices (in the rig's order) of a chirp selection over the rig's ``labels``.

    ``None`` selects every chirp; a string is comma-separated labels (``"A,C"``), one
    label (``"B"``) or, when every character is a label, their concatenation (``"AB"``
    is A+B); a sequence is the labels themselves.  Unknown or repeated labels are an
    :class:`ConfigError` naming the rig's labels.
    """
    names = tuple(labels)
    if spec is None:
        return tuple(range(len(names)))
    if isinstance(spec, str):
        text = spec.strip()
        if "," in text:
            parts = [part.strip() for part in text.split(",")]
        elif text in names:
            parts = [text]
        else:
            parts = list(text)
    else:
        parts = [str(part) for part in spec]
    known = ", ".join(names)
    unknown = [part for part in parts if part not in names]
    if not parts or unknown:
        what = f"unknown label(s) {', '.join(map(repr, unknown))}" if unknown else "no label"
        raise ConfigError(
            f"chirps {spec!r}: {what}; pick from the rig's chirp labels {known} (e.g. A, A,B or AB)"
        )
    if len(set(parts)) != len(parts):
        raise ConfigError(f"chirps {spec!r}: a label is given twice; the rig's labels are {known}")
    return tuple(sorted(names.index(part) for part in parts))


def default_rig() -> RigConfig:
    """The reference setup of the paper."""
    return RigConfig()


def _check(ok: bool, name: str, value: Any, expected: str) -> None:
    if not ok:
        raise ConfigError(f"{name} = {value!r} is invalid: expected {expected}")


def _coerce(cls: type, section: str, data: dict[str, Any]) -> Any:
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - fields)
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(repr(k) for k in unknown)} in [{section}]; "
            f"known keys: {', '.join(sorted(fields))}"
        )
    hints = typing.get_type_hints(cls)
    return cls(
        **{key: _coerce_value(f"{section}.{key}", value, hints[key]) for key, value in data.items()}
    )


def _coerce_value(name: str, value: Any, hint: Any) -> Any:
    """``value`` read from TOML, checked against and converted to the field's type hint
    (``bool``, ``int``, ``float``, ``str``, ``X | None``, ``tuple[X, ...]``)."""
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name} = {value!r} must be true or false")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{name} = {value!r} must be a number")
        try:
            return float(value)
        except OverflowError:  # an int beyond float range (TOML integers are unbounded)
            raise ConfigError(f"{name} = {value!r} is too large for a number") from None
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name} = {value!r} must be an integer")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name} = {value!r} must be a string")
        return value
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        (inner,) = (a for a in args if a is not type(None))
        return None if value is None else _coerce_value(name, value, inner)
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        if not isinstance(value, list):
            raise ConfigError(f"{name} = {value!r} must be a list")
        return tuple(_coerce_value(f"{name}[{i}]", v, args[0]) for i, v in enumerate(value))
    raise ConfigError(f"{name} has an unsupported type {hint!r}")  # pragma: no cover


def rig_from_dict(data: dict[str, Any], where: str = "rig") -> RigConfig:
    """Build a rig from parsed TOML; unknown sections or keys are a :class:`ConfigError`."""
    known = {"name", "radar", "lidar", "labels"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(
            f"{where}: unknown section(s) {', '.join(map(repr, unknown))}; known: {sorted(known)}"
        )
    try:
        name = data.get("name", "rdbev-reference")
        if not isinstance(name, str):
            raise ConfigError(f"name = {name!r} must be a string")
        return RigConfig(
            name=name,
            radar=_coerce(RadarConfig, "radar", _section(data, "radar")),
            lidar=_coerce(LidarConfig, "lidar", _section(data, "lidar")),
            labels=_coerce(LabelConfig, "labels", _section(data, "labels")),
        )
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _section(data: dict[str, Any], name: str) -> dict[str, Any]:
    value = data.get(name, {})
    if not isinstance(value, dict):
        raise ConfigError(f"[{name}] must be a table, got {value!r}")
    return value


def load_rig(path: str | Path | None) -> RigConfig:
    """Load a rig TOML file; ``None`` gives the reference rig."""
    if path is None:
        return default_rig()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(
            f"{p}: rig file not found; pass an existing --rig file or omit it"
        ) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{p}: not UTF-8 text (byte {exc.start}: {exc.reason}); a rig file is TOML"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc}); fix the file") from None
    return rig_from_dict(data, where=str(p))


def rig_to_dict(rig: RigConfig) -> dict[str, Any]:
    """A JSON/TOML-ready dict (tuples as lists) that :func:`rig_from_dict` reads back."""

    def plain(value: Any) -> Any:
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        return value

    out: dict[str, Any] = {"name": rig.name}
    for section in ("radar", "lidar", "labels"):
        obj = getattr(rig, section)
        out[section] = {k: plain(v) for k, v in dataclasses.asdict(obj).items() if v is not None}
    return out


def with_radar(rig: RigConfig, **changes: Any) -> RigConfig:
    """``rig`` with the given ``[radar]`` fields replaced (checked as in a rig file):
    ``with_radar(rig, time_offset_ms=60.0)``."""
    known = {f.name for f in dataclasses.fields(RadarConfig)}
    unknown = sorted(set(changes) - known)
    if unknown:
        raise ConfigError(f"unknown radar field(s) {', '.join(map(repr, unknown))}")
    return dataclasses.replace(rig, radar=dataclasses.replace(rig.radar, **changes))


def rig_to_toml(rig: RigConfig) -> str:
    """TOML text of a rig, as written beside simulated logs."""
    return tomli_w.dumps(rig_to_dict(rig))
