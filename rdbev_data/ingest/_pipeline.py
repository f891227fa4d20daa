"""``rdbev ingest``: raw logs -> paired, split, Zarr dataset.

Two passes over each recording keep memory flat whatever the log length:
pass 1 decodes every frame but keeps only its time, pairing and sequence cuts are
computed on those time arrays, and pass 2 decodes again and streams each paired
frame straight into its sequence group.  A sequence becomes visible only when it
is complete (the store renames it into place), so rerunning an interrupted ingest
skips the sequences already written and completes the rest.  With ``--replace`` the
store stages the new sequences and swaps them in at finalize, so the old ones stay
readable until then.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from ..config import RigConfig, SplitConfig, SyncConfig
from ..errors import SourceError
from ..records import CubeFrame, LidarFrame, PairResult
from ._frames import DecodeCounts, iter_lidar_frames, iter_radar_frames, radar_time, scan_times
from ._select import select_streams

T = TypeVar("T")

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
    append: bool = False
    replace: bool = False
    workers: int = 1
    scheduler: str | None = None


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
    gaps: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    log: dict[str, Any] = field(default_factory=dict)


@dataclass
class IngestReport:
    """What ingest did: frames per sequence, pairs, drops by reason, skipped inputs."""

    output: str
    recordings: list[RecordingReport] = field(default_factory=list)
    sequences: list[SequenceReport] = field(default_factory=list)
    skipped_inputs: list[str] = field(default_factory=list)
    splits: dict[str, int] = field(default_factory=dict)
    replaced: list[str] = field(default_factory=list)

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
            "replaced": self.replaced,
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
    name = recording_name(recording)
    for k in range(len(pairs)):
        _buffer_until(
            k, radar_buf, radar_it, radar_pair, f"{name}: radar frame {int(pairs.radar_index[k])}"
        )
        _buffer_until(
            k, lidar_buf, lidar_it, lidar_pair, f"{name}: LiDAR frame {int(pairs.lidar_index[k])}"
        )
        yield k, radar_buf.pop(k), lidar_buf.pop(k)


def _buffer_until(
    k: int,
    buffer: dict[int, T],
    frames: Iterator[tuple[int, T]],
    pair_of: dict[int, int],
    what: str,
) -> None:
    """Read ``frames`` ((ordinal, frame) in log order) into ``buffer`` (pair index ->
    frame, for the ordinals ``pair_of`` pairs) until pair ``k``'s frame, ``what``, is in."""
    while k not in buffer:
        try:
            ordinal, frame = next(frames)
        except StopIteration:
            raise SourceError(
                f"{what} seen in pass 1 is missing in pass 2; the log changed while ingesting"
            ) from None
        if ordinal in pair_of:
            buffer[pair_of[ordinal]] = frame


def recording_name(recording: Any) -> str:
    return ", ".join(str(r.path) for r in recording.sources)


@dataclass
class _RecordingResult:
    recording: RecordingReport
    sequences: list[SequenceReport]
    frame_counts: dict[str, int]


def ingest_recording(
    path: Path, where: str, stem: str, writer: Any, options: IngestOptions, done: set[str]
) -> _RecordingResult:
    """Ingest one recording into its own sequence groups (one executor task).

    ``path`` is absolute, as the task may run in another working folder (a Dask
    worker); ``where`` names the recording as the user gave it, in the report and as
    the sequences' source.  The task owns every sequence group it writes; the
    coordinator owns the index, the splits and the root record.  Sequences already
    complete are skipped."""
    from ..sources import open_recording
    from ..split import cut_sequences
    from ..sync import gap_report, on_lidar_clock

    rec = open_recording([path])
    selection = select_streams(
        rec.streams(), options.rig, where, options.radar_topics, options.lidar_topics
    )
    scan = scan_times(
        rec,
        selection,
        time_source=options.sync.time_source,
        keep_incomplete=options.keep_incomplete,
        payload_field=options.rig.radar.payload_field,
    )
    offset_ns = options.rig.radar.time_offset_ns  # radar times go on the LiDAR's clock
    scan.radar_time_ns = on_lidar_clock(scan.radar_time_ns, offset_ns)
    if scan.radar_time_ns.size == 0:
        raise SourceError(
            f"{where}: no {'complete ' if not options.keep_incomplete else ''}radar cube "
            f"frames in {', '.join(s.name for s in selection.radar)} "
            f"(radar report: {scan.assembler_stats or 'none'})"
        )
    if scan.lidar_time_ns.size == 0:
        raise SourceError(f"{where}: the LiDAR stream {selection.lidar.name!r} has no messages")
    pairs = _pair(scan.radar_time_ns, scan.lidar_time_ns, options)
    max_offset_ms = options.sync.max_offset_ns(options.rig.radar) / 1e6
    if len(pairs) == 0:
        raise SourceError(
            f"{where}: no radar frame lies within {max_offset_ms:g} ms "
            "of a LiDAR frame; check the clocks or raise --max-offset-ms"
        )
    anchor_times = (
        scan.lidar_time_ns[pairs.lidar_index]
        if options.sync.anchor == "lidar"
        else scan.radar_time_ns[pairs.radar_index]
    )
    slices = cut_sequences(anchor_times, options.split.gap_s)
    seq_ids = [f"{stem}-{m:03d}" for m in range(len(slices))]
    start_ns = int(min(scan.radar_time_ns.min(), scan.lidar_time_ns.min()))
    end_ns = int(max(scan.radar_time_ns.max(), scan.lidar_time_ns.max()))
    periods_ns = {
        "radar": (scan.radar_time_ns, int(1e9 / options.rig.radar.frame_rate_hz)),
        "lidar": (scan.lidar_time_ns, int(1e9 / options.rig.lidar.frame_rate_hz)),
    }
    gaps = {
        sensor: [
            g.to_dict()
            for g in gap_report(np.sort(times), period, start_ns=start_ns, end_ns=end_ns)
        ]
        for sensor, (times, period) in periods_ns.items()
    }
    counts = DecodeCounts()
    frames_iter = _paired_frames(rec, selection, pairs, options, counts)
    sequences: list[SequenceReport] = []
    frame_counts: dict[str, int] = {}
    for seq_id, sl in zip(seq_ids, slices, strict=True):
        n = sl.stop - sl.start
        frame_counts[seq_id] = n
        if seq_id in done:
            sequences.append(SequenceReport(seq_id, where, n, skipped_existing=True))
            for _ in range(n):
                next(frames_iter)
            continue
        with writer.sequence_writer(seq_id, source=where, expected_frames=n) as seq:
            for _ in range(n):
                k, radar, lidar = next(frames_iter)
                points = lidar.points if lidar is not None else np.zeros((0, 4), dtype=np.float32)
                extra = None
                if options.keep_incomplete:
                    extra = {"complete": radar.complete, "missing_fraction": radar.missing_fraction}
                seq.append(
                    cube=radar.cube,
                    radar_time_ns=radar_time(radar, options.sync.time_source) - offset_ns,
                    sensor_time=radar.sensor_time,
                    frame_counter=radar.frame_counter,
                    points=points,
                    lidar_time_ns=int(scan.lidar_time_ns[pairs.lidar_index[k]]),
                    extra=extra,
                )
        sequences.append(SequenceReport(seq_id, where, n))
    report = RecordingReport(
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
        gaps=gaps,
        log=rec.report() if hasattr(rec, "report") else {},
    )
    return _RecordingResult(report, sequences, frame_counts)


def _duplicates(
    opened: list[tuple[Path, list[dict[str, Any]]]], existing: list[dict[str, Any]]
) -> dict[Path, set[str]]:
    """Recordings whose files were ingested before (same SHA-256): path -> old paths."""
    by_sha = {s["sha256"]: s["path"] for s in existing}
    out: dict[Path, set[str]] = {}
    for path, records in opened:
        old = {by_sha[r["sha256"]] for r in records if r["sha256"] in by_sha}
        if old:
            out[path] = old
    return out


def _sequences_of(old_paths: set[str], sequence_sources: dict[str, str]) -> set[str]:
    """Sequences whose source is one of ``old_paths`` or a folder holding one."""
    hits = set()
    for seq_id, source in sequence_sources.items():
        for old in old_paths:
            if source == old or old.startswith(source.rstrip("/") + "/"):
                hits.add(seq_id)
    return hits


def ingest(
    paths: Sequence[str | Path],
    output: str | Path,
    options: IngestOptions,
    progress: Progress | None = None,
) -> IngestReport:
    """Ingest raw logs into the dataset at ``output`` (see the module docstring).

    Recordings are ingested by ``options.workers`` local processes or the Dask cluster
    at ``options.scheduler`` (:mod:`rdbev_data.parallel`), one task per recording."""
    from ..parallel import make_executor
    from ..sources import open_recording
    from ..split import assign_splits
    from ..store import DatasetWriter, local_path

    notify = progress or _noop
    recordings, skipped = expand_inputs(paths)
    report = IngestReport(output=str(output), skipped_inputs=skipped)
    opened = [(path, _source_records(open_recording([path]))) for path in recordings]
    sources = [s for _, recs in opened for s in recs]
    writer = DatasetWriter(
        local_path(output, "write").absolute(),  # tasks write through it, maybe elsewhere
        rig=options.rig,
        sync=options.sync,
        split=options.split,
        sources=sources,
        overwrite=options.overwrite and not options.append,
        append=options.append,
    )
    # Read after opening the writer: that finishes a replace which stopped half-way,
    # and the record it leaves is the one this run appends to.
    previous = _root_record(output) if options.append else None
    kept_splits: dict[str, str] = {}
    replaced_splits: dict[str, str] = {}
    if options.append:
        # Only sequences of the last finalized ingest count as "already in the dataset";
        # complete sequences of an interrupted append are resumed like any rerun.
        finalized = {s["id"] for s in (previous or {}).get("sequences", [])}
        kept_splits = {k: v for k, v in writer.existing_splits().items() if k in finalized}
        sources_of = {k: v for k, v in writer.sequence_sources().items() if k in kept_splits}
        dupes = _duplicates(opened, (previous or {}).get("sources", []))
        replaced = _sequences_of(set().union(*dupes.values()), sources_of) if dupes else set()
        if replaced and not options.replace:
            path, old = next(iter(dupes.items()))
            raise SourceError(
                f"{path}: already in the dataset (same SHA-256 as {sorted(old)[0]}); "
                "pass --replace to ingest it again in place of its old sequences"
            )
        # The old sequences stay readable until finalize swaps their replacements in.
        writer.replace_sequences(sorted(replaced))
        replaced_splits = {k: kept_splits.pop(k) for k in sorted(replaced)}
        report.replaced = sorted(replaced)
    done = writer.completed_sequences()
    used_stems = {sid.rsplit("-", 1)[0] for sid in kept_splits}
    tasks = []
    for path in recordings:
        stem = _sequence_stem(path, used_stems)
        tasks.append((path.absolute(), str(path), stem, writer, options, done))
    executor = make_executor(options.workers, options.scheduler)
    frame_counts: dict[str, int] = {}
    try:
        for path, result in zip(recordings, executor.map(ingest_recording, tasks), strict=True):
            notify(
                "recording", {"recording": str(path), "frames": sum(result.frame_counts.values())}
            )
            report.recordings.append(result.recording)
            report.sequences.extend(result.sequences)
            frame_counts.update(result.frame_counts)
    finally:
        executor.close()

    splits = dict(kept_splits)
    splits.update({k: v for k, v in replaced_splits.items() if k in frame_counts})
    new_counts = {k: v for k, v in frame_counts.items() if k not in splits}
    if new_counts:
        splits.update(
            assign_splits(
                new_counts, options.split.val_fraction, options.split.seed, options.split.split_file
            )
        )
    for seq in report.sequences:
        seq.split = splits[seq.id]
    kept_frames = {s["id"]: int(s["n_frames"]) for s in (previous or {}).get("sequences", [])}
    for seq_id, split in splits.items():
        n = frame_counts[seq_id] if seq_id in frame_counts else kept_frames[seq_id]
        report.splits[split] = report.splits.get(split, 0) + n
    writer.finalize(splits, report.to_dict())
    return report


def _root_record(output: str | Path) -> dict[str, Any] | None:
    """The root record of an existing dataset at ``output`` (None when there is none)."""
    from ..errors import DatasetError
    from ..store import open_dataset

    try:
        return dict(open_dataset(output).record)
    except DatasetError:
        return None
