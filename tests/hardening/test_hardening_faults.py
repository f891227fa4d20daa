"""Faults: ``rdbev ingest`` and ``rdbev labels`` killed with SIGKILL at random points,
a full disk, a flipped byte in a stored chunk, and a reader opening the dataset while an
ingest writes to it.  Nothing complete is lost, a rerun finishes the job with the same
arrays as an uninterrupted run, and nothing half-written ever looks valid."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import hardening_logs as hl
import numpy as np
import pytest

from rdbev_data.errors import DatasetError, RdbevError
from rdbev_data.store import DatasetCorruptError, open_dataset

RDBEV = [sys.executable, "-m", "rdbev_cli.main"]
LOGS = ("a.mcap", "b.mcap", "c.mcap")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """Three recordings (three sequences) and the rig."""
    root = tmp_path_factory.mktemp("fault-inputs")
    for k, name in enumerate(LOGS):
        hl.write_log(root / name, "mcap", seconds=3.0, seed=20 + k)
    hl.write_rig(root / "rig.toml")
    return root


def _ingest_args(inputs: Path, out: Path, *more: str) -> list[str]:
    return [
        "ingest",
        *(str(inputs / n) for n in LOGS),
        "-o",
        str(out),
        "--rig",
        str(inputs / "rig.toml"),
        *more,
    ]


def _run(args: list[str], timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*RDBEV, *args], capture_output=True, text=True, timeout=timeout)


def _run_killed(args: list[str], delay_s: float) -> int | None:
    """Start ``rdbev ARGS``, SIGKILL it after ``delay_s``; the exit code if it finished
    first, else None."""
    proc = subprocess.Popen([*RDBEV, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        return proc.wait(timeout=delay_s)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        return None


def _arrays(path: Path, labels: bool = False) -> dict[str, np.ndarray]:
    """Every array of every sequence, and the index (minus nothing: it is deterministic)."""
    ds = open_dataset(path)
    out: dict[str, np.ndarray] = {}
    for info in ds.sequences():
        seq = ds.sequence(info.id)
        for rel in (
            "radar/cube",
            "radar/time_ns",
            "radar/sensor_time",
            "radar/frame_counter",
            "lidar/time_ns",
            "lidar/points",
            "lidar/offsets",
        ):
            out[f"{info.id}/{rel}"] = np.asarray(seq.array(rel)[:])
        if labels:
            out[f"{info.id}/labels"] = np.asarray(seq.labels("0.5")[:])
    for name, column in ds.index().to_pydict().items():
        out[f"index/{name}"] = np.asarray(column)
    return out


def _assert_same(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> None:
    assert sorted(got) == sorted(want)
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


def _assert_nothing_half_visible(path: Path) -> None:
    """Whatever a killed run left: every visible sequence folder is complete and reads
    whole; temporary folders are hidden (dot names)."""
    folder = path / "sequences"
    if not folder.is_dir():
        return
    from rdbev_data.store._fsops import read_node_attrs

    for entry in folder.iterdir():
        if entry.name.startswith(".") or not entry.is_dir():
            continue
        attrs = read_node_attrs(entry)
        assert attrs is not None and attrs.get("complete") is True, entry


@pytest.fixture(scope="module")
def reference(inputs, tmp_path_factory) -> tuple[Path, float]:
    """An uninterrupted ingest (in a child, like the killed ones) and its wall time."""
    out = tmp_path_factory.mktemp("fault-ref") / "ref.zarr"
    start = time.perf_counter()
    proc = _run(_ingest_args(inputs, out))
    assert proc.returncode == 0, proc.stderr
    return out, time.perf_counter() - start


@pytest.mark.slow
def test_sigkilled_ingest_is_finished_by_a_rerun(inputs, reference, tmp_path) -> None:
    ref, wall_s = reference
    want = _arrays(ref)
    rng = np.random.default_rng(7)
    killed = 0
    for trial, fraction in enumerate(sorted(rng.uniform(0.3, 0.95, size=4))):
        out = tmp_path / f"trial{trial}.zarr"
        if _run_killed(_ingest_args(inputs, out), fraction * wall_s) is None:
            killed += 1
        _assert_nothing_half_visible(out)
        if trial == 3:  # the rerun itself is killed too, then rerun again
            _run_killed(_ingest_args(inputs, out), 0.6 * wall_s)
            _assert_nothing_half_visible(out)
        proc = _run(_ingest_args(inputs, out))
        assert proc.returncode == 0, proc.stderr
        assert hl.invoke(["validate", str(out)], expect=(0,))
        _assert_same(_arrays(out), want)
    assert killed >= 2, "the kills all came too late to interrupt anything"


@pytest.mark.slow
def test_sigkilled_labels_are_finished_by_a_rerun(reference, tmp_path) -> None:
    ref, _ = reference
    labelled = tmp_path / "labelled.zarr"
    shutil.copytree(ref, labelled)
    start = time.perf_counter()
    proc = _run(["labels", str(labelled), "--res", "0.5"])
    assert proc.returncode == 0, proc.stderr
    wall_s = time.perf_counter() - start
    want = _arrays(labelled, labels=True)
    killed = 0
    for trial, fraction in enumerate((0.45, 0.7, 0.9)):
        out = tmp_path / f"trial{trial}.zarr"
        shutil.copytree(ref, out)
        if _run_killed(["labels", str(out), "--res", "0.5"], fraction * wall_s) is None:
            killed += 1
        assert open_dataset(out).sequences()  # the dataset stays readable throughout
        proc = _run(["labels", str(out), "--res", "0.5"])
        assert proc.returncode == 0, proc.stderr
        assert hl.invoke(["validate", str(out)], expect=(0,))
        _assert_same(_arrays(out, labels=True), want)
    assert killed >= 1


# -- a full disk ---------------------------------------------------------------------------------


@pytest.fixture
def small_disk(tmp_path):
    """A 6 MB tmpfs (root only; skipped elsewhere or when mount fails)."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    where = tmp_path / "disk"
    where.mkdir()
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=6m", "tmpfs", str(where)], capture_output=True
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.decode().strip()}")
    yield where
    subprocess.run(["umount", "-l", str(where)], check=False)


def test_full_disk_is_one_clean_error_and_leaves_nothing_valid_looking(
    small_disk, tmp_path
) -> None:
    """A dataset of about 14 MB (incompressible cubes) into 6 MB."""
    shape = (2, 8, 32, 16)
    rig = hl.rig_with_cube(shape)
    rig_path = tmp_path / "rig.toml"
    rig_path.write_text(hl.rig_to_toml(rig))
    radar = [hl.T0_NS + int(i * 1e9 / 18) for i in range(420)]
    lidar = [hl.T0_NS + int(i * 1e8) for i in range(234)]
    log = hl.write_timed_log(
        tmp_path / "big.mcap", "mcap", radar, lidar, shape=shape, full_range=True
    )
    out = small_disk / "ds.zarr"
    result = hl.invoke(
        ["ingest", str(log.path), "-o", str(out), "--rig", str(rig_path)], expect=(1,)
    )
    assert "No space left on device" in result.stderr
    _assert_nothing_half_visible(out)
    check = hl.invoke(["validate", str(out)], expect=(1,))
    assert "not finalized" in check.output or "invalid" in check.output
    with pytest.raises(DatasetError):
        open_dataset(out)


# -- a flipped byte ------------------------------------------------------------------------------


def _flip(path: Path, at: int) -> None:
    with path.open("r+b") as fh:
        fh.seek(at)
        byte = fh.read(1)
        fh.seek(at)
        fh.write(bytes([byte[0] ^ 0x10]))


def test_flipped_byte_in_a_cube_chunk_is_named_by_validate_and_readers(reference, tmp_path) -> None:
    ref, _ = reference
    ds_path = tmp_path / "flipped.zarr"
    shutil.copytree(ref, ds_path)
    seq_id = open_dataset(ds_path).sequences()[1].id
    shards = (ds_path / "sequences" / seq_id / "radar" / "cube" / "c").rglob("*")
    (shard,) = sorted(p for p in shards if p.is_file())[-1:]
    _flip(shard, 40)  # inside the first chunk of the shard
    result = hl.invoke(["validate", str(ds_path)], expect=(1,))
    frame = 16 * int(shard.relative_to(shard.parents[5]).parts[0])  # 16 frames per shard
    assert (
        f"sequences/{seq_id}/radar/cube: frame {frame} (chunk {frame}): crc32c checksum mismatch"
        in result.stdout
    )
    reader = open_dataset(ds_path).sequence(seq_id)
    with pytest.raises(
        DatasetCorruptError, match=rf"sequences/{seq_id}/radar/cube frame {frame} is corrupt"
    ):
        reader.cube(frame)
    np.testing.assert_array_equal(
        reader.cube(frame + 1), open_dataset(ref).sequence(seq_id).cube(frame + 1)
    )


def test_flipped_byte_in_the_points_fails_labels_in_one_line(reference, tmp_path) -> None:
    ref, _ = reference
    ds_path = tmp_path / "flipped.zarr"
    shutil.copytree(ref, ds_path)
    seq_id = open_dataset(ds_path).sequences()[0].id
    (shard,) = [
        p
        for p in (ds_path / "sequences" / seq_id / "lidar" / "points").rglob("*")
        if p.is_file() and p.name != "zarr.json"
    ][:1]
    _flip(shard, 64)
    result = hl.invoke(["labels", str(ds_path), "--res", "0.5"], expect=(1,))
    assert f"sequences/{seq_id}/lidar/points" in result.stderr and "corrupt" in result.stderr


# -- a reader while ingest writes ----------------------------------------------------------------


def _read_everything(path: Path) -> tuple[str, ...]:
    ds = open_dataset(path)
    ids = []
    for info in ds.sequences():
        seq = ds.sequence(info.id)
        assert seq.radar_time_ns.shape == (info.n_frames,)
        for k in range(seq.n_frames):
            seq.cube(k)
            seq.points(k)
        ids.append(info.id)
    return tuple(ids)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["append", "rerun"])
def test_reader_sees_old_or_new_complete_state_while_ingest_writes(
    inputs, reference, tmp_path, mode
) -> None:
    ref, _ = reference
    ds_path = tmp_path / "live.zarr"
    rig = str(inputs / "rig.toml")
    if mode == "append":
        first = ["ingest", str(inputs / LOGS[0]), "-o", str(ds_path), "--rig", rig]
        assert _run(first).returncode == 0
        args = [
            "ingest",
            *(str(inputs / n) for n in LOGS[1:]),
            "-o",
            str(ds_path),
            "--rig",
            rig,
            "--append",
        ]
    else:
        shutil.copytree(ref, ds_path)
        args = _ingest_args(inputs, ds_path)
    before = _read_everything(ds_path)
    proc = subprocess.Popen([*RDBEV, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    states: dict[tuple[str, ...], int] = {}
    failures: list[str] = []
    while proc.poll() is None:
        try:
            state = _read_everything(ds_path)
            states[state] = states.get(state, 0) + 1
        except (RdbevError, AssertionError) as exc:
            failures.append(f"{type(exc).__name__}: {exc}")
    _, err = proc.communicate()
    assert proc.returncode == 0, err.decode()
    after = _read_everything(ds_path)
    assert failures == [], failures[:3]
    assert set(states) <= {before, after}, states
    assert sum(states.values()) >= 3, "the reader hardly ran; the test proves nothing"
    if mode == "append":
        assert len(after) == 3 and len(before) == 1
    with contextlib.suppress(FileNotFoundError):
        assert not [p for p in (ds_path / "sequences").iterdir() if p.name.startswith(".tmp-")]
