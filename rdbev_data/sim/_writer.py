"""Simulated sequences -> raw logs, through the project's own encoders and writers.

Output layout of ``simulate(OUT, ...)``:

- ``OUT/seq_XXXX.mcap`` (mcap), ``OUT/seq_XXXX/`` (rosbag2: a bag directory),
  ``OUT/seq_XXXX.bag`` (rosbag1), or ``OUT/seq_XXXX/radar.pcap`` + ``lidar.mcap`` (pcap:
  a folder of files recorded together).  Radar datagrams are ``ethernet_msgs/msg/Packet``
  messages on ``/radar/packets`` (UDP datagrams to port 55555 in pcap), LiDAR scans
  ``sensor_msgs/msg/PointCloud2`` on ``/lidar/points``.
- ``OUT/rig.toml``: the rig, for ``rdbev ingest OUT/* --rig OUT/rig.toml`` (the nominal
  one: a simulation with rig errors logs the true radar but writes the rig it was given).
- ``OUT/truth/seq_XXXX.npz``: occupancy truth per LiDAR scan (:mod:`._truth`).
- ``OUT/simulation.json``: the report (what was simulated and injected: datagram
  faults, and under ``rig_errors`` the radar mount error, clock offset and rx mirroring
  with the true radar pose and radar-LiDAR time offset), written last.

Each sequence is written under ``OUT/.partial/`` and moved into place when complete, so
an interrupted run leaves no half log that looks whole (rerun with ``overwrite``).

Datagrams of a frame arrive back to back at the link rate after the frame's receive
time; the message counter runs on across frames and wraps at 65536.  Messages are
written in receive-time order.  Nothing depends on the wall clock, so the same call
writes the same bytes.
"""

from __future__ import annotations

import heapq
import json
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import RigConfig, default_rig, rig_to_toml
from ..errors import SimError
from ..lidar import encode_pointcloud2
from ..parallel import make_executor
from ..radar import FaultSpec, encode_frame_datagrams, inject_faults
from ..sources import LogWriter, encode_packet_cdr
from ._lidar import LidarScan
from ._objects import SurfaceClass
from ._rigerror import true_radar
from ._sequence import LidarEvent, RadarEvent, SequenceSim, SimOptions, frame_count
from ._truth import TruthWriter

__all__ = ["FORMATS", "ProgressFn", "SequenceReport", "SimReport", "simulate"]

FORMATS = ("mcap", "rosbag2", "rosbag1", "pcap")
PACKET_MSGTYPE = "ethernet_msgs/msg/Packet"
POINTCLOUD2_MSGTYPE = "sensor_msgs/msg/PointCloud2"
# Ethernet (14 + 4 FCS + 8 preamble + 12 gap) + IPv4 (20) + UDP (8) bytes per datagram.
_WIRE_OVERHEAD_BYTES = 66

ProgressFn = Callable[[str, dict[str, Any]], None]
# Sequences are written here and moved into the output folder when complete.
STAGING_DIR = ".partial"


@dataclass
class SequenceReport:
    """What one simulated sequence holds; paths are relative to the output folder."""

    seq_id: str
    paths: list[str]
    truth_path: str
    radar_frames: int
    lidar_scans: int
    datagrams: int
    lidar_points: int
    clipped_values: int
    max_abs_count: int
    mean_scatterers: float
    ego_speed_mps: float
    curvature_per_m: float
    objects: dict[str, int]
    faults: dict[str, int] = field(default_factory=dict)
    #: Slowest and fastest ego speed (m/s); ``ego_speed_mps`` is the mean.
    ego_speed_range_mps: tuple[float, float] = (0.0, 0.0)
    #: The ego's speed profile ``{"times_s": [...], "speeds_mps": [...]}`` (knots,
    #: linear in between), or None when it drives one constant speed.
    ego_profile: dict[str, list[float]] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class SimReport:
    """The result of :func:`simulate`."""

    out_dir: str
    format: str
    seed: int
    seconds: float
    rig_path: str
    fault_spec: dict[str, float] | None
    sequences: list[SequenceReport] = field(default_factory=list)
    #: What makes the true rig differ from ``rig.toml`` (see :func:`rig_errors`).
    rig_errors: dict[str, Any] = field(default_factory=dict)

    def totals(self) -> dict[str, int]:
        keys = ("radar_frames", "lidar_scans", "datagrams", "lidar_points", "clipped_values")
        out = {k: sum(getattr(s, k) for s in self.sequences) for k in keys}
        faults: dict[str, int] = {}
        for s in self.sequences:
            for k, v in s.faults.items():
                faults[k] = faults.get(k, 0) + v
        out.update({f"faults_{k}": v for k, v in faults.items()})
        return out

    def to_dict(self) -> dict[str, Any]:
        """The fields in order, with ``totals`` before the ``sequences`` they sum."""
        out = asdict(self)
        sequences = out.pop("sequences")
        return {**out, "totals": self.totals(), "sequences": sequences}


def _noop(event: str, info: dict[str, Any]) -> None:
    return None


def rig_errors(rig: RigConfig, options: SimOptions) -> dict[str, Any]:
    """The ``rig_errors`` record of ``simulation.json``: the injected mount error
    (degrees, metres), clock offset (ms) and rx mirroring, and what they make true: the
    radar pose in the LiDAR frame (``true_radar``) and ``time_offset_ms``, how much later
    the radar's receive times are than the LiDAR's for the same instant (the clock offset
    plus the radar's link latency minus the LiDAR's)."""
    true = true_radar(rig.radar, options.mount_error, options.mirror_rx)
    offset_s = options.radar.latency_s + options.clock_offset_s - options.lidar.latency_s
    return {
        "mount_error": asdict(options.mount_error),
        "clock_offset_ms": round(options.clock_offset_s * 1e3, 6),
        "mirror_rx": options.mirror_rx,
        "true_radar": {"x_m": true.x_m, "y_m": true.y_m, "yaw_deg": true.yaw_deg},
        "time_offset_ms": round(offset_s * 1e3, 6),
    }


def _log_paths(out: Path, seq_id: str, fmt: str) -> list[Path]:
    if fmt == "mcap":
        return [out / f"{seq_id}.mcap"]
    if fmt == "rosbag2":
        return [out / seq_id]
    if fmt == "rosbag1":
        return [out / f"{seq_id}.bag"]
    return [out / seq_id / "radar.pcap", out / seq_id / "lidar.mcap"]


class _SequenceLog:
    """The open writer(s) of one sequence, fed in receive-time order through a heap."""

    def __init__(self, paths: list[Path], fmt: str, options: SimOptions) -> None:
        self.fmt = fmt
        self.options = options
        self._heap: list[tuple[int, int, int, bytes]] = []
        self._order = 0
        if fmt == "pcap":
            paths[0].parent.mkdir(parents=True, exist_ok=True)
            self.radar = LogWriter(paths[0], "pcap")
            self.lidar = LogWriter(paths[1], "mcap", compression=options.mcap_compression)
        else:
            self.radar = self.lidar = LogWriter(
                paths[0],
                fmt,
                storage=options.rosbag2_storage,
                compression=options.mcap_compression,
            )
            self.radar.add_stream(options.radar_topic, PACKET_MSGTYPE)
        self.lidar.add_stream(options.lidar_topic, POINTCLOUD2_MSGTYPE)

    def push_datagrams(self, time_ns: np.ndarray, datagrams: list[bytes]) -> None:
        for t, dg in zip(time_ns.tolist(), datagrams, strict=True):
            heapq.heappush(self._heap, (t, self._order, 0, dg))
            self._order += 1

    def flush_until(self, time_ns: int | None) -> None:
        """Write every queued datagram received at or before ``time_ns`` (None: all)."""
        opts = self.options
        while self._heap and (time_ns is None or self._heap[0][0] <= time_ns):
            t, _, _, dg = heapq.heappop(self._heap)
            if self.fmt == "pcap":
                self.radar.write_datagram(t, opts.udp_port, dg, sender_port=opts.sender_port)
            else:
                cdr = encode_packet_cdr(
                    dg,
                    t,
                    sender_port=opts.sender_port,
                    receiver_port=opts.udp_port,
                    frame_id="radar",
                )
                self.radar.write(opts.radar_topic, t, cdr)

    def write_lidar(self, time_ns: int, cdr: bytes) -> None:
        self.flush_until(time_ns)
        self.lidar.write(self.options.lidar_topic, time_ns, cdr)

    def close(self) -> None:
        self.flush_until(None)
        self.radar.close()
        if self.lidar is not self.radar:
            self.lidar.close()


def _publish(staging: Path, seq_id: str, fmt: str, out: Path, overwrite: bool) -> None:
    """Move a finished sequence's log(s) from the staging folder into ``out``, so an
    interrupted run never leaves a log that looks complete."""
    top = _log_paths(staging, seq_id, fmt)[0].relative_to(staging).parts[0]
    target = out / top
    if target.exists():
        if not overwrite:
            raise SimError(f"{str(target)!r} exists; pass --overwrite or choose an empty folder")
        if target.is_dir():
            names = {p.name for p in target.iterdir()}
            ours = "metadata.yaml" in names or names <= {"radar.pcap", "lidar.mcap"}
            if not ours:
                raise SimError(
                    f"{str(target)!r} is a folder that is not a simulated log; "
                    "move it away before simulating into this folder"
                )
            shutil.rmtree(target)
        else:
            target.unlink()
    (staging / top).replace(target)
    staging.rmdir()


def datagram_times_ns(start_ns: int, datagrams: list[bytes], link_bits_per_s: float) -> np.ndarray:
    """int64 receive times of datagrams sent back to back from ``start_ns``."""
    sizes = np.array([len(d) + _WIRE_OVERHEAD_BYTES for d in datagrams], np.float64)
    gaps = sizes * 8.0 / link_bits_per_s * 1e9
    offsets = np.concatenate([[0.0], np.cumsum(gaps[:-1])]) if len(datagrams) else np.zeros(0)
    return start_ns + np.rint(offsets).astype(np.int64)


def encode_scan(scan: LidarScan) -> bytes:
    """CDR of one simulated scan: the ``sensor_msgs/msg/PointCloud2`` the logs hold."""
    columns = (scan.x, scan.y, scan.z, scan.intensity, scan.ring, scan.time_s)
    return encode_pointcloud2(*columns, stamp_ns=scan.stamp_ns, frame_id="lidar")


def _simulate_one(
    sim: SequenceSim,
    out: Path,
    fmt: str,
    faults: FaultSpec | None,
    overwrite: bool,
    notify: ProgressFn,
) -> SequenceReport:
    opts = sim.options
    paths = _log_paths(out, sim.seq_id, fmt)
    staging = out / STAGING_DIR / sim.seq_id
    if staging.exists():  # left by an interrupted run: ours to remove
        shutil.rmtree(staging)
    staged = _log_paths(staging, sim.seq_id, fmt)
    staging.mkdir(parents=True)
    truth = TruthWriter(opts.grid)
    counter = sim.first_message_counter
    n_datagrams = n_points = clipped = 0
    max_abs, scatterers = 0, 0
    fault_counts: dict[str, int] = {}
    log = _SequenceLog(staged, fmt, opts)
    try:
        for event in sim.events(with_truth=True):
            if isinstance(event, RadarEvent):
                frame, stats = event.frame, event.stats
                datagrams = encode_frame_datagrams(
                    frame, message_counter=counter, datagram_size=opts.datagram_size
                )
                counter = (counter + len(datagrams)) % 65536
                if faults is not None:
                    datagrams, counts = inject_faults(datagrams, faults, sim.fault_rng(event.index))
                    for k, v in counts.items():
                        fault_counts[k] = fault_counts.get(k, 0) + int(v)
                log.flush_until(frame.time_ns)
                log.push_datagrams(
                    datagram_times_ns(frame.time_ns, datagrams, opts.radar.link_bits_per_s),
                    datagrams,
                )
                n_datagrams += len(datagrams)
                clipped += stats.clipped_values
                max_abs = max(max_abs, stats.max_abs_count)
                scatterers += stats.n_scatterers
                notify("radar", {"seq_id": sim.seq_id, "frame": frame.frame_counter})
            elif isinstance(event, LidarEvent) and event.truth is not None:
                scan = event.scan
                log.write_lidar(scan.time_ns, encode_scan(scan))
                truth.add(event.truth, scan.time_ns, scan.stamp_ns)
                n_points += len(scan)
                notify("lidar", {"seq_id": sim.seq_id, "scan": scan.index})
    finally:
        log.close()
    _publish(staging, sim.seq_id, fmt, out, overwrite)
    truth_path = truth.write(out / "truth" / f"{sim.seq_id}.npz")
    ego = sim.scene.ego
    speeds = [ego.speed(t) for t in np.linspace(0.0, sim.seconds, 201)]
    profile = None
    if ego.profile is not None:
        profile = {
            "times_s": [round(t, 6) for t in ego.profile.times_s],
            "speeds_mps": [round(v, 6) for v in ego.profile.speeds_mps],
        }
    kinds: dict[str, int] = {}
    for obj in sim.scene.objects:
        name = SurfaceClass(obj.shape.kind).name.lower()
        kinds[name] = kinds.get(name, 0) + 1
    return SequenceReport(
        seq_id=sim.seq_id,
        paths=[str(p.relative_to(out)) for p in paths],
        truth_path=str(truth_path.relative_to(out)),
        radar_frames=sim.n_radar,
        lidar_scans=sim.n_lidar,
        datagrams=n_datagrams,
        lidar_points=n_points,
        clipped_values=clipped,
        max_abs_count=max_abs,
        mean_scatterers=round(scatterers / max(sim.n_radar, 1), 1),
        ego_speed_mps=round(float(np.mean(speeds)), 3),
        curvature_per_m=round(sim.scene.road.curvature_per_m, 6),
        objects=dict(sorted(kinds.items())),
        faults=fault_counts,
        ego_speed_range_mps=(round(min(speeds), 3), round(max(speeds), 3)),
        ego_profile=profile,
    )


def _sequence_task(
    index: int,
    seconds: float,
    seed: int,
    rig: RigConfig,
    options: SimOptions,
    out: Path,
    fmt: str,
    faults: FaultSpec | None,
    overwrite: bool,
    progress: ProgressFn = _noop,
) -> SequenceReport:
    """Simulate and write one sequence (a top-level function, so processes can run it)."""
    sim = SequenceSim(index, seconds=seconds, seed=seed, rig=rig, options=options)
    return _simulate_one(sim, out, fmt, faults, overwrite, progress)


def simulate(
    out_dir: str | Path,
    *,
    sequences: int = 3,
    seconds: float = 10.0,
    seed: int = 0,
    fmt: str = "mcap",
    faults: FaultSpec | None = None,
    rig: RigConfig | None = None,
    options: SimOptions | None = None,
    overwrite: bool = False,
    workers: int = 1,
    progress: ProgressFn | None = None,
) -> SimReport:
    """Simulate ``sequences`` drives of ``seconds`` each and write them as ``fmt`` logs
    into ``out_dir`` (layout in the module docstring).

    ``faults`` is a :class:`rdbev_data.radar.FaultSpec` applied to every radar frame's
    datagrams (the report counts what was injected).  ``progress(event, info)`` is called
    with ``"sequence"`` (info: seq_id, index, radar_frames, lidar_scans), then
    ``"radar"`` / ``"lidar"`` per frame, then ``"sequence_done"`` (info: report).
    ``workers`` > 1 simulates sequences in that many processes (same bytes as one
    worker; progress then comes per sequence only, without the per-frame events).
    """
    if fmt not in FORMATS:
        raise SimError(f"format {fmt!r} is not supported; use one of {', '.join(FORMATS)}")
    if not isinstance(sequences, int) or sequences < 1:
        raise SimError(f"sequences = {sequences!r} must be an integer >= 1")
    if not seconds > 0:
        raise SimError(f"seconds = {seconds!r} must be > 0")
    if not isinstance(workers, int) or workers < 1:
        raise SimError(f"workers = {workers!r} must be an integer >= 1")
    rig = rig or default_rig()
    opts = options or SimOptions()
    notify = progress or _noop
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SimError(f"{str(out)!r} is a file; give a folder for the simulated logs")
    planned = [p for i in range(sequences) for p in _log_paths(out, f"seq_{i:04d}", fmt)]
    existing = [str(p) for p in planned if p.exists()]
    if existing and not overwrite:
        raise SimError(f"{existing[0]!r} exists; pass --overwrite or choose an empty folder")
    out.mkdir(parents=True, exist_ok=True)
    rig_path = out / "rig.toml"
    rig_path.write_text(rig_to_toml(rig), encoding="utf-8")
    report = SimReport(
        str(out),
        fmt,
        seed,
        float(seconds),
        str(rig_path.relative_to(out)),
        asdict(faults) if faults is not None else None,
        rig_errors=rig_errors(rig, opts),
    )
    n_radar = frame_count(seconds, rig.radar.frame_rate_hz)
    n_lidar = frame_count(seconds, rig.lidar.frame_rate_hz)
    tasks = [(i, seconds, seed, rig, opts, out, fmt, faults, overwrite) for i in range(sequences)]

    def announce(index: int) -> None:
        frames = {"radar_frames": n_radar, "lidar_scans": n_lidar}
        notify("sequence", {"seq_id": f"seq_{index:04d}", "index": index, **frames})

    if workers == 1:
        for task in tasks:
            announce(task[0])
            seq_report = _sequence_task(*task, progress=notify)
            report.sequences.append(seq_report)
            notify("sequence_done", {"report": seq_report})
    else:
        for task in tasks:  # frames are counted when a whole sequence is back
            announce(task[0])
        executor = make_executor(min(workers, sequences))
        try:
            for seq_report in executor.map(_sequence_task, tasks):
                report.sequences.append(seq_report)
                notify("sequence_done", {"report": seq_report})
        finally:
            executor.close()
    staging = out / STAGING_DIR
    if staging.is_dir() and not any(staging.iterdir()):
        staging.rmdir()
    (out / "simulation.json").write_text(
        json.dumps(report.to_dict(), indent=2) + "\n", encoding="utf-8"
    )
    return report
