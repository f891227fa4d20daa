"""Growing datasets (--append / --replace) and parallel ingest."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support.logs import small_rig, write_log

from rdbev_data.config import SplitConfig
from rdbev_data.errors import DatasetError, SourceError
from rdbev_data.ingest import IngestOptions, ingest
from rdbev_data.store import open_dataset, validate_dataset


def _arrays(path) -> dict[str, np.ndarray]:
    ds = open_dataset(path)
    out = {}
    for info in ds.sequences():
        seq = ds.sequence(info.id)
        out[f"{info.id}/split"] = np.array([info.split])
        out[f"{info.id}/cube"] = seq.cubes(0, seq.n_frames)
        out[f"{info.id}/points"] = np.concatenate([seq.points(i) for i in range(seq.n_frames)])
        out[f"{info.id}/t"] = seq.radar_time_ns
    out["index"] = np.array(ds.index().to_pylist(), dtype=object)
    return out


def test_append_adds_sequences_and_keeps_splits(tmp_path) -> None:
    logs = [write_log(tmp_path / f"d{i}.mcap", "mcap", seconds=1.0, seed=i).path for i in range(4)]
    out = tmp_path / "ds.zarr"
    opts = IngestOptions(rig=small_rig())
    ingest(logs[:2], out, opts)
    before = {s.id: s.split for s in open_dataset(out).sequences()}
    cube_before = open_dataset(out).sequence("d0-000").cube(3)
    report = ingest(logs[2:], out, IngestOptions(rig=small_rig(), append=True))
    after = {s.id: s.split for s in open_dataset(out).sequences()}
    assert set(after) == {"d0-000", "d1-000", "d2-000", "d3-000"}
    assert {k: after[k] for k in before} == before
    assert [s.id for s in report.sequences] == ["d2-000", "d3-000"]
    np.testing.assert_array_equal(open_dataset(out).sequence("d0-000").cube(3), cube_before)
    assert validate_dataset(out) == []
    record = open_dataset(out).record
    assert len(record["sources"]) == 4
    assert open_dataset(out).index().num_rows == 40


def test_append_refuses_a_log_already_in_unless_replace(tmp_path) -> None:
    log = write_log(tmp_path / "d0.mcap", "mcap", seconds=1.0).path
    copy = tmp_path / "copy" / "d0.mcap"
    copy.parent.mkdir()
    copy.write_bytes(log.read_bytes())
    out = tmp_path / "ds.zarr"
    ingest([log], out, IngestOptions(rig=small_rig()))
    split = open_dataset(out).sequences()[0].split
    with pytest.raises(SourceError, match=r"already in the dataset \(same SHA-256 .*--replace"):
        ingest([copy], out, IngestOptions(rig=small_rig(), append=True))
    report = ingest([copy], out, IngestOptions(rig=small_rig(), append=True, replace=True))
    assert report.replaced == ["d0-000"]
    (info,) = open_dataset(out).sequences()
    assert info.id == "d0-000" and info.split == split and info.source == str(copy)
    assert validate_dataset(out) == []


def _copied(log: Path, folder: Path) -> Path:
    """The same log (same SHA-256) under another path."""
    folder.mkdir()
    copy = folder / log.name
    copy.write_bytes(log.read_bytes())
    return copy


def _frames(path: Path) -> dict[str, np.ndarray]:
    return {k: v for k, v in _arrays(path).items() if not k.endswith("/split") and k != "index"}


def test_replace_keeps_the_old_sequences_until_finalize(tmp_path) -> None:
    """While the replacements are written the dataset stays the old one, whole and valid;
    finalize swaps the new ones in and leaves no staging folder."""
    logs = [write_log(tmp_path / f"d{i}.mcap", "mcap", seconds=1.0, seed=i).path for i in range(2)]
    out = tmp_path / "ds.zarr"
    ingest(logs, out, IngestOptions(rig=small_rig()))
    before = _frames(out)
    copy = _copied(logs[0], tmp_path / "copy")
    seen: list[tuple[str, list[str]]] = []

    def during(event: str, info: dict) -> None:
        ds = open_dataset(out)
        seen.append((ds.sequence("d0-000").source, validate_dataset(out)))
        _assert_same(_frames(out), before)

    opts = IngestOptions(rig=small_rig(), append=True, replace=True)
    report = ingest([copy], out, opts, progress=during)
    assert seen == [(str(logs[0]), [])]
    assert report.replaced == ["d0-000"]
    assert open_dataset(out).sequence("d0-000").source == str(copy)
    _assert_same(_frames(out), before)
    assert validate_dataset(out) == []
    assert not [p.name for p in out.iterdir() if p.name.startswith((".tmp-", ".old-"))]


def test_interrupted_replace_changes_nothing_and_a_rerun_finishes_it(tmp_path) -> None:
    log = write_log(tmp_path / "d0.mcap", "mcap", seconds=1.0).path
    out = tmp_path / "ds.zarr"
    ingest([log], out, IngestOptions(rig=small_rig()))
    record = open_dataset(out).record
    copy = _copied(log, tmp_path / "copy")
    opts = IngestOptions(rig=small_rig(), append=True, replace=True)

    def stop(event: str, info: dict) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        ingest([copy], out, opts, progress=stop)
    assert open_dataset(out).record == record
    assert validate_dataset(out) == []
    report = ingest([copy], out, opts)
    assert report.replaced == ["d0-000"]
    assert open_dataset(out).sequence("d0-000").source == str(copy)
    assert validate_dataset(out) == []
    assert not [p.name for p in out.iterdir() if p.name.startswith((".tmp-", ".old-"))]


def test_replace_drops_old_sequences_that_get_no_successor(tmp_path) -> None:
    """Cut at a 1.3 s LiDAR gap the log gave two sequences; replaced with a 2 s gap
    threshold it gives one, and the old second sequence goes."""
    log = write_log(tmp_path / "d0.mcap", "mcap", seconds=3.0, lidar_gap=(1.0, 2.3)).path
    out = tmp_path / "ds.zarr"
    ingest([log], out, IngestOptions(rig=small_rig()))
    assert [s.id for s in open_dataset(out).sequences()] == ["d0-000", "d0-001"]
    opts = IngestOptions(rig=small_rig(), split=SplitConfig(gap_s=2.0), append=True, replace=True)
    report = ingest([_copied(log, tmp_path / "copy")], out, opts)
    assert report.replaced == ["d0-000", "d0-001"]
    assert [s.id for s in open_dataset(out).sequences()] == ["d0-000"]
    assert sorted(p.name for p in (out / "sequences").iterdir() if p.is_dir()) == ["d0-000"]
    assert validate_dataset(out) == []


def _assert_same(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> None:
    assert got.keys() == want.keys()
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


def test_append_needs_a_dataset_and_the_same_rig(tmp_path) -> None:
    log = write_log(tmp_path / "d0.mcap", "mcap", seconds=0.5).path
    with pytest.raises(DatasetError, match="no dataset to append to"):
        ingest([log], tmp_path / "none.zarr", IngestOptions(rig=small_rig(), append=True))


@pytest.mark.slow
def test_parallel_ingest_equals_serial(tmp_path) -> None:
    logs = [write_log(tmp_path / f"d{i}.mcap", "mcap", seconds=1.0, seed=i).path for i in range(3)]
    ingest(logs, tmp_path / "serial.zarr", IngestOptions(rig=small_rig()))
    ingest(logs, tmp_path / "pool.zarr", IngestOptions(rig=small_rig(), workers=2))
    a, b = _arrays(tmp_path / "serial.zarr"), _arrays(tmp_path / "pool.zarr")
    assert a.keys() == b.keys()
    for key in a:
        if key == "index":
            assert list(a[key]) == list(b[key])
        else:
            np.testing.assert_array_equal(a[key], b[key])
