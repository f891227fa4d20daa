"""``rdbev ingest``: raw logs -> paired, split, Zarr dataset.

Two passes over each recording keep memory flat whatever the log length:
pass 1 decodes every frame but keeps only its time, pairing and sequence cuts are
computed on those time arrays, and pass 2 decodes again and streams each paired
frame straight into its sequence group.  A sequence becomes visible only when it
is complete (the store renames it into place), so rerunning an interrupted ingest
skips the sequences already written and completes the rest.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import RigConfig, SplitConfig, SyncConfig
from ..errors import SourceError
from ..records import CubeFrame, LidarFrame, PairResult
from ._frames import DecodeCounts, iter_lidar_frames, iter_radar_frames, radar_time, scan_times
from ._select import select_streams

# Files that sit beside logs (a simulator's rig.toml and truth, notes) and are not logs.
_NOT_LOG_SUFFIXES = {".toml", ".npz", ".json", ".yaml", ".yml", ".txt", ".md", ".png", ".csv"}
_ID_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")

Progress = Callable[[str, dict[str, Any]], None]


@dataclass(frozen=True)
class IngestOptions:
    """Everything ``rdbev ingest`` takes besides the paths."""

    rig: RigConfig
    sync: SyncConfig = SyncConfig()
    split: SplitConfig = SplitConfig()
    radar_topics: tuple[str, ...] = ()
    lidar_topics: tuple[str, ...] = ()
    keep_incomplete: bool = False
    overwrite: bool = False


@dataclass
class SequenceReport:
    id: str
    recording: str
    frames: int
    split: str = ""
    skipped_existing: bool = False


@dataclass
class RecordingReport:
    path: str
    radar_streams: list[str]
    lidar_stream: str
    radar_frames: int
    lidar_frames: int
    pairs: int
    unpaired_radar: int
    unpaired_lidar: int
    offset_stats: dict[str, float]
    radar: dict[str, Any]
    decode: dict[str, Any]
    sequences: list[str]


@dataclass
class IngestReport:
    """What ingest did: frames per sequence, pairs, drops by reason, skipped inputs."""

    output: str
    recordings: list[RecordingReport] = field(default_factory=list)
    sequences: list[SequenceReport] = field(default_factory=list)
    skipped_inputs: list[str] = field(default_factory=list)
    splits: dict[str, int] = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return sum(s.frames for s in self.sequences)

    def to_dict(self) -> dict[str, Any]:
        return {
            "output": self.output,
            "frames": self.frames,
            "splits": self.splits,
            "sequences": [asdict(s) for s in self.sequences],
            "recordings": [asdict(r) for r in self.recordings],
            "skipped_inputs": self.skipped_inputs,
        }


def _noop(event: str, info: dict[str, Any]) -> None:
    return None


def expand_inputs(paths: Sequence[str | Path]) -> tuple[list[Path], list[str]]:
    """Recordings to ingest, and the inputs skipped because they are not logs."""
    recordings: list[Path] = []
    skipped: list[str] = []
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise SourceError(f"{path}: no such file or folder; check the path")
        if path.is_file() and path.suffix.lower() in _NOT_LOG_SUFFIXES:
            skipped.append(f"{path} (not a log: {path.suffix} file)")
            continue
        if path.is_dir() and not any(
            p.is_file() and p.suffix.lower() not in _NOT_LOG_SUFFIXES for p in path.rglob("*")
        ):
            skipped.append(f"{path} (folder holds no log files)")
            continue
        recordings.append(path)
    if not recordings:
        raise SourceError(
            "no raw logs among the inputs"
            + (f" (skipped: {'; '.join(skipped)})" if skipped else "")
            + "; pass pcap/pcapng, .bag, ROS 2 bag or .mcap files or folders"
        )
    return recordings, skipped


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 22), b""):
            digest.update(block)
    return digest.hexdigest()


def _source_records(recording: Any) -> list[dict[str, Any]]:
    out = []
    for reader in recording.sources:
        path = Path(reader.path)
        files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
        for f in files:
            out.append(
                {
                    "path": str(f),
                    "format": reader.format,
                    "size_bytes": f.stat().st_size,
                    "sha256": _sha256(f),
                }
            )
    return out


def _sequence_stem(path: Path, used: set[str]) -> str:
    stem = path.name
    for suffix in (".mcap", ".bag", ".db3", ".pcapng", ".pcap"):
        if stem.lower().endswith(suffix):
            stem = stem[: -len(suffix)]
            break
    stem = _ID_UNSAFE.sub("_", stem).strip("._-") or "log"
    candidate, n = stem, 1
    while candidate in used:
        n += 1
        candidate = f"{stem}_{n}"
    used.add(candidate)
    return candidate


def _pair(scan_radar: np.ndarray, scan_lidar: np.ndarray, opts: IngestOptions) -> PairResult:
    from ..sync import pair_frames

    return pair_frames(
        scan_radar,
        scan_lidar,
        opts.sync.max_offset_ns(opts.rig.radar),
        anchor=opts.sync.anchor,
    )


def _paired_frames(
    recording: Any,
    selection: Any,
    pairs: PairResult,
    opts: IngestOptions,
    counts: DecodeCounts,
) -> Iterator[tuple[int, CubeFrame, LidarFrame | None]]:
    """Pass 2: (pair index, radar frame, LiDAR frame) in pair order.

    Pairs are monotone in both ordinals when both clocks run forwards; frames that
    arrive before their pair is due wait in small buffers (clock jumps)."""
    radar_pair = {int(r): k for k, r in enumerate(pairs.radar_index)}
    lidar_pair = {int(li): k for k, li in enumerate(pairs.lidar_index)}
    radar_it = iter(
        enumerate(
            iter_radar_frames(
                recording,
                selection,
                keep_incomplete=opts.keep_incomplete,
                payload_field=opts.rig.radar.payload_field,
            )
        )
    )
    lidar_it = iter_lidar_frames(recording, selection, counts)
    radar_buf: dict[int, CubeFrame] = {}
    lidar_buf: dict[int, LidarFrame | None] = {}
    for k in range(len(pairs)):
        while k not in radar_buf:
            try:
                ordinal, frame = next(radar_it)
            except StopIteration:
                raise SourceError(
                    f"{recording_name(recording)}: radar frame {int(pairs.radar_index[k])} "
                    "seen in pass 1 is missing in pass 2; the log changed while ingesting"
                ) from None
            if ordinal in radar_pair:
                radar_buf[radar_pair[ordinal]] = frame
        while k not in lidar_buf:
            try:
                ordinal, lframe = next(lidar_it)
            except StopIteration:
                raise SourceError(
                    f"{recording_name(recording)}: LiDAR frame {int(pairs.lidar_index[k])} "
                    "seen in pass 1 is missing in pass 2; the log changed while ingesting"
                ) from None
            if ordinal in lidar_pair:
                lidar_buf[lidar_pair[ordinal]] = lframe
        yield k, radar_buf.pop(k), lidar_buf.pop(k)


def recording_name(recording: Any) -> str:
    return ", ".join(str(r.path) for r in recording.sources)


def ingest(
    paths: Sequence[str | Path],
    output: str | Path,
    options: IngestOptions,
    progress: Progress | None = None,
) -> IngestReport:
    """Ingest raw logs into the dataset at ``output`` (see the module docstring)."""
    from ..sources import open_recording
    from ..split import assign_splits, cut_sequences
    from ..store import DatasetWriter

    notify = progress or _noop
    recordings, skipped = expand_inputs(paths)
    report = IngestReport(output=str(output), skipped_inputs=skipped)
    opened = [(path, open_recording([path])) for path in recordings]
    sources: list[dict[str, Any]] = []
    for _, rec in opened:
        sources.extend(_source_records(rec))

    writer = DatasetWriter(
        output,
        rig=options.rig,
        sync=options.sync,
        split=options.split,
        sources=sources,
        overwrite=options.overwrite,
    )
    done = writer.completed_sequences()
    used_stems: set[str] = set()
    frame_counts: dict[str, int] = {}
    for path, rec in opened:
        where = str(path)
        selection = select_streams(
            rec.streams(), options.rig, where, options.radar_topics, options.lidar_topics
        )
        notify("scan", {"recording": where})
        scan = scan_times(
            rec,
            selection,
            time_source=options.sync.time_source,
            keep_incomplete=options.keep_incomplete,
            payload_field=options.rig.radar.payload_field,
        )
        if scan.radar_time_ns.size == 0:
            raise SourceError(
                f"{where}: no {'complete ' if not options.keep_incomplete else ''}radar cube "
                f"frames in {', '.join(s.name for s in selection.radar)} "
                f"(radar report: {scan.assembler_stats or 'none'})"
            )
        if scan.lidar_time_ns.size == 0:
            raise SourceError(f"{where}: the LiDAR stream {selection.lidar.name!r} has no messages")
        pairs = _pair(scan.radar_time_ns, scan.lidar_time_ns, options)
        if len(pairs) == 0:
            raise SourceError(
                f"{where}: no radar frame lies within {options.sync.max_offset_ns(options.rig.radar) / 1e6:g} ms "
                "of a LiDAR frame; check the clocks or raise --max-offset-ms"
            )
        anchor_times = (
            scan.lidar_time_ns[pairs.lidar_index]
            if options.sync.anchor == "lidar"
            else scan.radar_time_ns[pairs.radar_index]
        )
        slices = cut_sequences(anchor_times, options.split.gap_s)
        stem = _sequence_stem(path, used_stems)
        seq_ids = [f"{stem}-{m:03d}" for m in range(len(slices))]
        counts = DecodeCounts()
        frames_iter = _paired_frames(rec, selection, pairs, options, counts)
        for seq_id, sl in zip(seq_ids, slices, strict=True):
            n = sl.stop - sl.start
            frame_counts[seq_id] = n
            if seq_id in done:
                report.sequences.append(SequenceReport(seq_id, where, n, skipped_existing=True))
                for _ in range(n):
                    next(frames_iter)
                continue
            notify("sequence", {"id": seq_id, "frames": n})
            with writer.sequence_writer(seq_id, source=where, expected_frames=n) as seq:
                for _ in range(n):
                    k, radar, lidar = next(frames_iter)
                    points = (
                        lidar.points if lidar is not None else np.zeros((0, 4), dtype=np.float32)
                    )
                    extra = None
                    if options.keep_incomplete:
                        extra = {
                            "complete": radar.complete,
                            "missing_fraction": radar.missing_fraction,
                        }
                    seq.append(
                        cube=radar.cube,
                        radar_time_ns=radar_time(radar, options.sync.time_source),
                        sensor_time=radar.sensor_time,
                        frame_counter=radar.frame_counter,
                        points=points,
                        lidar_time_ns=int(scan.lidar_time_ns[pairs.lidar_index[k]]),
                        extra=extra,
                    )
                    notify("frame", {"id": seq_id})
            report.sequences.append(SequenceReport(seq_id, where, n))
        report.recordings.append(
            RecordingReport(
                path=where,
                radar_streams=[s.name for s in selection.radar],
                lidar_stream=selection.lidar.name,
                radar_frames=int(scan.radar_time_ns.size),
                lidar_frames=int(scan.lidar_time_ns.size),
                pairs=len(pairs),
                unpaired_radar=pairs.unpaired_radar,
                unpaired_lidar=pairs.unpaired_lidar,
                offset_stats=dict(pairs.stats),
                radar=scan.assembler_stats,
                decode=asdict(counts),
                sequences=seq_ids,
            )
        )

    splits = assign_splits(
        frame_counts, options.split.val_fraction, options.split.seed, options.split.split_file
    )
    for seq in report.sequences:
        seq.split = splits[seq.id]
        report.splits[seq.split] = report.splits.get(seq.split, 0) + seq.frames
    writer.finalize(splits, report.to_dict())
    return report
