"""``rdbev calibrate``: gather each sequence's evidence, estimate, judge, report.

Sequences are read by ``workers`` local processes or a Dask cluster (one task per
sequence, :func:`._evidence.sequence_evidence`); the coordinator fits the time offset
(all sequences together, then each alone), then the mount with the cells moved by that
offset (all together, then each alone), and judges every quantity against the rig.
Memory stays bounded however large the dataset: the time offset needs a few numbers per
frame, and the mount reads at most :data:`MOUNT_FRAME_BUDGET` frames (every k-th frame
of each sequence beyond it).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..config import RigConfig, rig_to_toml, with_radar
from ..errors import ConfigError, LabelError
from ._doppler import single_tx_chirp
from ._evidence import SequenceEvidence, sequence_evidence
from ._mount import (
    MountFit,
    MountSamples,
    RadarMaps,
    check_structure,
    fit_mount,
    mirror_test,
    moving_frames,
)
from ._timing import SpeedSeries, TimeFit, fit_time_offset

__all__ = [
    "INSUFFICIENT",
    "QUANTITIES",
    "THRESHOLDS",
    "CalibrationReport",
    "Estimate",
    "SequenceCalibration",
    "calibrate",
    "calibrated_rig",
    "report_problems",
    "report_schema",
    "write_rig",
]

ProgressFn = Callable[[str, int, int], None]

#: The estimated quantities: JSON key -> (rig field, unit).
QUANTITIES: dict[str, tuple[str, str]] = {
    "yaw_deg": ("yaw_deg", "deg"),
    "x_m": ("x_m", "m"),
    "y_m": ("y_m", "m"),
    "time_offset_ms": ("time_offset_ms", "ms"),
}
#: A difference from the rig below this never asks for a recalibration: 0.5 deg is
#: 0.5 m at 60 m (one 0.5 m cell), 0.15 m under a third of one, 20 ms 0.2 m at 10 m/s.
THRESHOLDS: dict[str, float] = {"yaw_deg": 0.5, "x_m": 0.15, "y_m": 0.15, "time_offset_ms": 20.0}
INSUFFICIENT = "insufficient data"
_POOLED_BLOCKS = 8
#: The most frames whose radar maps and label cells the mount search holds (about 110 KB
#: a frame): beyond it every k-th frame of each sequence is read for the mount.
MOUNT_FRAME_BUDGET = 4000
_SPLITS = ("all", "train", "val")


@dataclass(frozen=True)
class Estimate:
    """One quantity: ``estimate`` (absolute, LiDAR frame / LiDAR clock) with its
    ``uncertainty`` (one standard deviation) or None for both, the ``rig``'s value, and
    the ``verdict``: "ok" (within the threshold or twice the uncertainty of the rig),
    "recalibrate", or "insufficient data" (then ``reason`` says what was missing)."""

    estimate: float | None
    uncertainty: float | None
    rig: float
    verdict: str
    reason: str = ""

    @staticmethod
    def judge(
        key: str, estimate: float | None, uncertainty: float | None, rig: float, reason: str
    ) -> Estimate:
        if estimate is None or uncertainty is None:
            return Estimate(None, None, rig, INSUFFICIENT, reason or "no estimate")
        off = abs(estimate - rig)
        verdict = "ok" if off <= max(THRESHOLDS[key], 2.0 * uncertainty) else "recalibrate"
        return Estimate(_round(estimate), _round(uncertainty), rig, verdict)

    def to_dict(self) -> dict[str, Any]:
        """The JSON object (``reason`` only when there is one)."""
        out = dataclasses.asdict(self)
        if not self.reason:
            del out["reason"]
        return out


def _round(value: float) -> float:
    return float(f"{value:.6g}")


@dataclass
class SequenceCalibration:
    """The estimates of one sequence (or of all pooled: ``id`` "all")."""

    id: str
    frames: int
    quantities: dict[str, Estimate]
    azimuth_mirrored: bool | None
    agreement_db: dict[str, float | None]

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "frames": self.frames,
            **{k: v.to_dict() for k, v in self.quantities.items()},
            "azimuth_mirrored": self.azimuth_mirrored,
            "agreement_db": self.agreement_db,
        }


@dataclass
class CalibrationReport:
    """What :func:`calibrate` found; ``to_dict`` is the JSON of ``schemas/calibration.schema.json``."""

    location: str
    res: str
    split: str
    pooled: SequenceCalibration
    sequences: list[SequenceCalibration] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def frames(self) -> int:
        return self.pooled.frames

    @property
    def verdict(self) -> str:
        """ "recalibrate" when any pooled quantity (or the rx order) needs it, "ok" when
        every one is ok, else "insufficient data"."""
        verdicts = {q.verdict for q in self.pooled.quantities.values()}
        if "recalibrate" in verdicts or self.pooled.azimuth_mirrored:
            return "recalibrate"
        return "ok" if verdicts == {"ok"} else INSUFFICIENT

    def to_dict(self) -> dict[str, Any]:
        # The pooled estimates are the top level; "all" and its frames say nothing there.
        pooled = {k: v for k, v in self.pooled.to_dict().items() if k not in ("id", "frames")}
        return {
            "dataset": self.location,
            "res": self.res,
            "split": self.split,
            "toolkit_version": __version__,
            "frames": self.frames,
            **pooled,
            "verdict": self.verdict,
            "sequences": [s.to_dict() for s in self.sequences],
            "seconds": round(self.seconds, 3),
        }


def _series(evidence: SequenceEvidence) -> SpeedSeries:
    origin = int(evidence.radar_time_ns[0]) if evidence.frames else 0
    return SpeedSeries(
        (evidence.radar_time_ns - origin).astype(np.float64) * 1e-9,
        evidence.radar_speed_mps,
        (evidence.lidar.time_ns - origin).astype(np.float64) * 1e-9,
        evidence.lidar.speed_mps,
    )


def _judge(
    label: str,
    frames: int,
    rig: RigConfig,
    timing: TimeFit,
    mount: MountFit,
) -> SequenceCalibration:
    radar = rig.radar
    time_ms = None if timing.offset_s is None else radar.time_offset_ms + timing.offset_s * 1e3
    time_sigma = None if timing.uncertainty_s is None else timing.uncertainty_s * 1e3
    quantities = {
        "yaw_deg": Estimate.judge(
            "yaw_deg", mount.yaw_deg, mount.yaw_uncertainty_deg, radar.yaw_deg, mount.reason
        ),
        "x_m": Estimate.judge("x_m", mount.x_m, mount.x_uncertainty_m, radar.x_m, mount.reason),
        "y_m": Estimate.judge("y_m", mount.y_m, mount.y_uncertainty_m, radar.y_m, mount.reason),
        "time_offset_ms": Estimate.judge(
            "time_offset_ms", time_ms, time_sigma, radar.time_offset_ms, timing.reason
        ),
    }
    agreement = {
        "rig": None if mount.rig_agreement_db is None else round(mount.rig_agreement_db, 4),
        "estimate": None if mount.agreement_db is None else round(mount.agreement_db, 4),
    }
    return SequenceCalibration(label, frames, quantities, mount.mirrored, agreement)


def _estimate(
    label: str,
    evidence: list[SequenceEvidence],
    rig: RigConfig,
    timing: TimeFit,
    tau_s: float,
    grid: RadarMaps,
    blocks: int | None,
    offset_range_m: float,
) -> SequenceCalibration:
    """The mount (rx order, then yaw, x, y) from the frames of ``evidence`` with the
    time offset ``tau_s`` left in their stamps, judged with ``timing``."""
    radar = rig.radar
    every = MountSamples.concat([e.mount for e in evidence])
    samples = moving_frames(every)
    if blocks is not None:
        samples = _regroup_blocks(samples, blocks)
    why = check_structure(samples, radar)
    if why:
        mount = MountFit.insufficient(samples.n_frames, why)
    else:
        mirrored, start = mirror_test(samples, radar, grid, tau_s, offset_range_m=offset_range_m)
        mount = fit_mount(
            samples, radar, grid, tau_s, mirrored, start, offset_range_m=offset_range_m
        )
    return _judge(label, sum(e.frames for e in evidence), rig, timing, mount)


def _regroup_blocks(samples: MountSamples, blocks: int) -> MountSamples:
    """The same samples with their jackknife stretches merged into at most ``blocks``."""
    unique, inverse = np.unique(samples.block, return_inverse=True)
    merged = (inverse * min(blocks, unique.size)) // max(unique.size, 1)
    return dataclasses.replace(samples, block=merged.astype(np.int64))


def calibrate(
    location: str | Path,
    res_m: float = 0.5,
    *,
    split: str = "all",
    workers: int = 1,
    scheduler: str | None = None,
    storage_options: dict[str, Any] | None = None,
    progress: ProgressFn | None = None,
) -> CalibrationReport:
    """Estimate the radar's mount and time offset from the dataset at ``location``
    (labels at ``res_m`` needed) over the sequences of ``split`` ("all", "train" or
    "val"); see :mod:`rdbev_data.calibrate`.  Raises :class:`LabelError` when the
    sequences have no labels at that resolution and :class:`ConfigError` on bad
    options; data that cannot support an estimate gives "insufficient data"."""
    from ..config import format_res
    from ..parallel import map_sequences
    from ..store import open_dataset

    started = time.perf_counter()
    if split not in _SPLITS:
        raise ConfigError(f"--split {split!r} is not one of {', '.join(_SPLITS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"--workers {workers!r} must be an integer >= 1")
    if not (isinstance(res_m, int | float) and math.isfinite(res_m) and res_m > 0):
        raise ConfigError(f"--res {res_m!r} must be a positive number of metres")
    dataset = open_dataset(location, storage_options)
    rig = dataset.rig
    key = format_res(float(res_m))
    infos = [i for i in dataset.sequences(None if split == "all" else split) if i.n_frames > 0]
    if not infos:
        raise LabelError(
            f"{dataset.location}: no {'' if split == 'all' else split + ' '}sequences with frames "
            "to calibrate on; ingest some logs first"
        )
    missing = [i.id for i in infos if key not in dataset.sequence(i.id).label_resolutions()]
    if missing:
        raise LabelError(
            f"{dataset.location}: sequence {missing[0]!r} has no labels at {key} m "
            f"({len(missing)} of {len(infos)} without); run `rdbev labels {location} --res {key}` first"
        )
    offset_range_m = 1.0
    local = str(location)
    if "://" not in local:
        local = os.path.abspath(local)
    # The mount reads every k-th frame once the dataset holds more than its budget, so
    # memory stays bounded however many frames there are; the time offset reads them all.
    total = sum(int(i.n_frames) for i in infos)
    stride = max(1, math.ceil(total / MOUNT_FRAME_BUDGET))
    tasks = [(local, i.id, key, rig.radar, offset_range_m, storage_options, stride) for i in infos]
    evidence = map_sequences(
        sequence_evidence, tasks, workers, scheduler, progress, lambda e: e.frames
    )

    grid = RadarMaps(rig.radar, single_tx_chirp(rig.radar))
    pooled_timing = fit_time_offset([_series(e) for e in evidence])
    tau = pooled_timing.offset_s or 0.0
    pooled = _estimate(
        "all", evidence, rig, pooled_timing, tau, grid, _POOLED_BLOCKS, offset_range_m
    )
    sequences = [
        _estimate(
            item.seq_id,
            [item],
            rig,
            fit_time_offset([_series(item)]),
            tau,
            grid,
            None,
            offset_range_m,
        )
        for item in evidence
    ]
    return CalibrationReport(
        dataset.location, key, split, pooled, sequences, time.perf_counter() - started
    )


def calibrated_rig(rig: RigConfig, report: CalibrationReport) -> RigConfig:
    """``rig`` with every pooled estimate applied (rounded to 0.001 deg, 1 mm, 0.1 ms),
    and its rx order reversed when the data say the azimuth runs the other way."""
    changes: dict[str, Any] = {}
    digits = {"yaw_deg": 3, "x_m": 3, "y_m": 3, "time_offset_ms": 1}
    for key, (field_name, _) in QUANTITIES.items():
        value = report.pooled.quantities[key].estimate
        if value is not None:
            changes[field_name] = round(value, digits[key])
    if report.pooled.azimuth_mirrored:
        radar = rig.radar
        changes["rx_positions_m"] = tuple(reversed(radar.rx_positions_m))
        changes["rx_gain"] = tuple(reversed(radar.rx_gain))
        changes["rx_phase_deg"] = tuple(reversed(radar.rx_phase_deg))
    return with_radar(rig, **changes)


def write_rig(path: str | Path, rig: RigConfig) -> Path:
    """Write ``rig`` as TOML to ``path`` (the folder must exist), under a temporary name
    renamed into place, so a failed write leaves an earlier file as it was."""
    target = Path(path)
    partial = target.with_name(f".{target.name}.partial")
    try:
        partial.write_text(rig_to_toml(rig), encoding="utf-8")
        os.replace(partial, target)
    except OSError as exc:
        partial.unlink(missing_ok=True)
        raise ConfigError(f"{target}: cannot write the rig ({exc.strerror or exc})") from exc
    return target


def report_schema() -> dict[str, Any]:
    """``schemas/calibration.schema.json``: the JSON of :class:`CalibrationReport`."""
    import importlib.resources
    import json

    text = (
        importlib.resources.files("rdbev_schemas")
        .joinpath("calibration.schema.json")
        .read_text("utf-8")
    )
    schema: dict[str, Any] = json.loads(text)
    return schema


def report_problems(data: dict[str, Any]) -> list[str]:
    """Where a report (``to_dict``) breaks the schema ('' lists nothing: valid)."""
    from jsonschema import Draft202012Validator

    validator = Draft202012Validator(report_schema())
    return [
        f"{'/'.join(str(p) for p in err.absolute_path) or '(top)'}: {err.message}"
        for err in validator.iter_errors(data)
    ]
