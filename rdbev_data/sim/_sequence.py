"""One simulated sequence: scene, sensor timing and frames, generated on demand.

Time line (seconds after the sequence start ``start_ns``): the radar measures frame k
at ``radar_offset_s + k / radar.frame_rate_hz`` and its start-of-frame datagram arrives
``latency_s`` later (that receive time is :attr:`CubeFrame.time_ns`), stamped
``clock_offset_s`` later still when the simulation injects a clock offset; LiDAR scan j starts
at ``j / lidar.frame_rate_hz`` (its header stamp) and is logged ``latency_s`` later.
The sensor clock counts 2^-32 s ticks since the radar booted (some minutes before the
sequence), running ``clock_drift_ppm`` fast or slow.

Every frame draws its randomness from its own generator seeded by (seed, sequence,
stream, frame), so frames can be made in any order, or again, with identical results.

The radar is :func:`~._rigerror.true_radar` of the rig's (``SimOptions.mount_error``,
``mirror_rx``): the rig describes the nominal radar, the logs hold the true one.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from ..config import GridSpec, RigConfig, default_rig
from ..errors import SimError
from ..records import BinProperties, CubeFrame
from ._lidar import LidarModel, LidarScan, LidarSimOptions
from ._radar import CubeStats, RadarModel, RadarSimOptions
from ._radar_scene import SceneScatterers
from ._rigerror import MountError, true_radar
from ._scene import Scene, SceneOptions, make_scene
from ._truth import TruthFrame, truth_frame

__all__ = [
    "LidarEvent",
    "RadarEvent",
    "SequenceSim",
    "SimOptions",
    "frame_count",
    "simulate_sequence",
]

# 2024-05-01T10:00:00Z: logs carry plausible wall-clock times, never the real clock.
_DEFAULT_START_NS = 1_714_557_600_000_000_000
_TICKS_PER_S = 2**32


class _Stream:
    SCENE = 0
    RADAR = 1
    LIDAR = 2
    FAULTS = 3
    CLOCK = 4


@dataclass(frozen=True)
class SimOptions:
    """Everything about a simulation that is not the rig.

    ``sequence_gap_s`` separates the start times of consecutive sequences.
    ``radar_offset_s`` puts radar frames out of phase with LiDAR scans.
    ``mcap_compression``: chunk compression of MCAP logs (lz4 by default: zstd makes
    files about a third smaller but doubles the cost of writing them).
    ``mount_error``, ``clock_offset_s`` and ``mirror_rx`` make the true radar differ
    from the rig's (:mod:`._rigerror`).
    """

    scene: SceneOptions = field(default_factory=SceneOptions)
    radar: RadarSimOptions = field(default_factory=RadarSimOptions)
    lidar: LidarSimOptions = field(default_factory=LidarSimOptions)
    grid: GridSpec = field(default_factory=GridSpec)
    start_ns: int = _DEFAULT_START_NS
    sequence_gap_s: float = 600.0
    radar_offset_s: float = 0.013
    clock_drift_ppm: float = 20.0
    udp_port: int = 55555
    sender_port: int = 55556
    datagram_size: int = 1458
    radar_topic: str = "/radar/packets"
    lidar_topic: str = "/lidar/points"
    rosbag2_storage: str = "sqlite3"
    mcap_compression: str = "lz4"
    mount_error: MountError = field(default_factory=MountError)
    clock_offset_s: float = 0.0
    mirror_rx: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.clock_offset_s) and abs(self.clock_offset_s) <= 1.0):
            raise SimError(
                f"clock_offset_s = {self.clock_offset_s!r} must be a number within +-1 s"
            )
        if self.sequence_gap_s <= 0:
            raise SimError(f"sequence_gap_s = {self.sequence_gap_s!r} must be > 0")
        for name in ("udp_port", "sender_port"):
            value = getattr(self, name)
            if not 0 < value < 65536:
                raise SimError(f"{name} = {value!r} must be a UDP port in 1..65535")


@dataclass
class RadarEvent:
    """A simulated radar frame and what went into it."""

    frame: CubeFrame
    stats: CubeStats
    index: int


@dataclass
class LidarEvent:
    """A simulated LiDAR scan and (when asked for) the truth at its stamp."""

    scan: LidarScan
    truth: TruthFrame | None = None


def frame_count(seconds: float, rate_hz: float) -> int:
    """Frames of a ``rate_hz`` sensor in a sequence of ``seconds`` (whole frames)."""
    return int(math.floor(seconds * rate_hz + 1e-9))


class SequenceSim:
    """Sequence ``index`` of a simulation: ``radar_frame(k)``, ``lidar_scan(j)``,
    ``truth(j)`` on demand and :meth:`events` in receive-time order."""

    def __init__(
        self,
        index: int,
        *,
        seconds: float,
        seed: int,
        rig: RigConfig | None = None,
        options: SimOptions | None = None,
    ) -> None:
        if not seconds > 0:
            raise SimError(f"seconds = {seconds!r} must be > 0")
        if index < 0:
            raise SimError(f"sequence index {index!r} must be >= 0")
        self.index = index
        self.seed = seed
        self.seconds = float(seconds)
        self.rig = rig or default_rig()
        self.options = options or SimOptions()
        self.seq_id = f"seq_{index:04d}"
        self.scene: Scene = make_scene(
            self._rng(_Stream.SCENE), self.seconds, self.rig.lidar.height_m, self.options.scene
        )
        self.true_radar = true_radar(
            self.rig.radar, self.options.mount_error, self.options.mirror_rx
        )
        self.radar = RadarModel(self.true_radar, self.options.radar)
        self.lidar = LidarModel(self.rig.lidar, self.options.lidar)
        self.scatterers = SceneScatterers(self.scene, self.radar)
        self.n_radar = frame_count(self.seconds, self.rig.radar.frame_rate_hz)
        self.n_lidar = frame_count(self.seconds, self.rig.lidar.frame_rate_hz)
        self.start_ns = self.options.start_ns + int(
            round(index * self.options.sequence_gap_s * 1e9)
        )
        clock = self._rng(_Stream.CLOCK)
        self.uptime_s = float(clock.uniform(60.0, 900.0))
        self.drift = 1.0 + float(clock.uniform(-1.0, 1.0)) * self.options.clock_drift_ppm * 1e-6
        self.first_frame_counter = int(clock.integers(0, 1 << 20))
        self.first_message_counter = int(clock.integers(0, 1 << 16))
        cfg = self.rig.radar
        self.bin_properties = BinProperties(
            float(np.float32(cfg.doppler_bin_mps)),
            float(np.float32(cfg.range_gate_m)),
            float(np.float32(1.0 / cfg.doppler_bin_mps)),
        )

    def _rng(self, stream: int, frame: int = 0) -> np.random.Generator:
        return np.random.default_rng([self.seed, self.index, stream, frame])

    def fault_rng(self, frame: int) -> np.random.Generator:
        """The generator fault injection uses for radar frame ``frame``."""
        return self._rng(_Stream.FAULTS, frame)

    # -- timing ------------------------------------------------------------------------

    def radar_measure_s(self, k: int) -> float:
        return self.options.radar_offset_s + k / self.rig.radar.frame_rate_hz

    def radar_time_ns(self, k: int) -> int:
        """Receive time of radar frame ``k``'s start-of-frame datagram (with the
        injected clock offset)."""
        t = self.radar_measure_s(k) + self.options.radar.latency_s + self.options.clock_offset_s
        return self.start_ns + int(round(t * 1e9))

    def lidar_stamp_ns(self, j: int) -> int:
        return self.start_ns + int(round(j / self.rig.lidar.frame_rate_hz * 1e9))

    def lidar_time_ns(self, j: int) -> int:
        return self.lidar_stamp_ns(j) + int(round(self.options.lidar.latency_s * 1e9))

    @property
    def time_offset_s(self) -> float:
        """How much later radar receive times are than LiDAR receive times for the same
        instant: what ``rdbev calibrate`` should find with receive-time pairing."""
        opts = self.options
        return opts.radar.latency_s + opts.clock_offset_s - opts.lidar.latency_s

    def sensor_time(self, k: int) -> int:
        """Radar port-header timestamp of frame ``k`` (2^-32 s ticks since boot)."""
        seconds = (self.uptime_s + self.radar_measure_s(k)) * self.drift
        return int(round(seconds * _TICKS_PER_S))

    # -- frames ------------------------------------------------------------------------

    def radar_frame(self, k: int) -> RadarEvent:
        """Radar frame ``k`` as the radar sends it, and what went into it."""
        if not 0 <= k < self.n_radar:
            raise SimError(f"radar frame {k!r} out of range 0..{self.n_radar - 1}")
        snapshot = self.scene.snapshot(self.radar_measure_s(k))
        scat = self.scatterers.scatterers(snapshot)
        cube, stats = self.radar.synthesize(scat, self._rng(_Stream.RADAR, k))
        time_ns = self.radar_time_ns(k)
        frame = CubeFrame(
            cube=cube,
            frame_counter=(self.first_frame_counter + k) & 0xFFFFFFFF,
            sensor_time=self.sensor_time(k),
            time_ns=time_ns,
            bin_properties=self.bin_properties,
            header_stamp_ns=time_ns,
            udp_port=self.options.udp_port,
        )
        return RadarEvent(frame, stats, k)

    def lidar_scan(self, j: int, with_truth: bool = False) -> LidarEvent:
        """LiDAR scan ``j`` and, when asked, the truth at its stamp (one scene snapshot)."""
        if not 0 <= j < self.n_lidar:
            raise SimError(f"LiDAR scan {j!r} out of range 0..{self.n_lidar - 1}")
        snapshot = self.scene.snapshot(j / self.rig.lidar.frame_rate_hz)
        scan = self.lidar.scan(
            self.scene,
            snapshot,
            self._rng(_Stream.LIDAR, j),
            j,
            self.lidar_stamp_ns(j),
            self.lidar_time_ns(j),
        )
        truth = truth_frame(self.scene, snapshot, self.options.grid) if with_truth else None
        return LidarEvent(scan, truth)

    def truth(self, j: int, grid: GridSpec | None = None) -> TruthFrame:
        """Occupancy truth at LiDAR scan ``j``'s stamp, on ``grid`` (default: the options')."""
        if not 0 <= j < self.n_lidar:
            raise SimError(f"LiDAR scan {j!r} out of range 0..{self.n_lidar - 1}")
        snapshot = self.scene.snapshot(j / self.rig.lidar.frame_rate_hz)
        return truth_frame(self.scene, snapshot, grid or self.options.grid)

    def events(self, with_truth: bool = False) -> Iterator[RadarEvent | LidarEvent]:
        """Radar frames and LiDAR scans in order of their receive time."""
        order = [(self.radar_time_ns(k), 0, k) for k in range(self.n_radar)]
        order += [(self.lidar_time_ns(j), 1, j) for j in range(self.n_lidar)]
        heapq.heapify(order)
        while order:
            _, kind, i = heapq.heappop(order)
            yield self.radar_frame(i) if kind == 0 else self.lidar_scan(i, with_truth)


def simulate_sequence(
    index: int = 0,
    *,
    seconds: float = 1.0,
    seed: int = 0,
    rig: RigConfig | None = None,
    options: SimOptions | None = None,
) -> Iterator[CubeFrame | LidarScan]:
    """The frames of one sequence without writing anything: :class:`CubeFrame` s and
    :class:`LidarScan` s in receive-time order, exactly as :func:`simulate` logs them."""
    sim = SequenceSim(index, seconds=seconds, seed=seed, rig=rig, options=options)
    for event in sim.events():
        yield event.frame if isinstance(event, RadarEvent) else event.scan
