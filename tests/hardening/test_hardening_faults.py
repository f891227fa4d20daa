"""Faults: ``rdbev ingest`` and ``rdbev labels`` killed with SIGKILL at random points,
``ingest --append --replace`` killed at each step of its commit, a full disk, a flipped
byte in a stored chunk, and a reader opening the dataset while an ingest writes to it.
Nothing complete is lost, a rerun finishes the job with the same arrays as an
uninterrupted run, and nothing half-written ever looks valid."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import support.hardening as hl

from rdbev_data.errors import DatasetError, RdbevError
from rdbev_data.store import (
    SEQUENCE_ARRAYS,
    DatasetCorruptError,
    _fsops,
    open_dataset,
    read_node_attrs,
    validate_dataset,
)

RDBEV = [sys.executable, "-m", "rdbev_cli.main"]
LOGS = ("a.mcap", "b.mcap", "c.mcap")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """Three recordings (three sequences) and the rig."""
    root = tmp_path_factory.mktemp("fault-inputs")
    for k, name in enumerate(LOGS):
        hl.write_log(root / name, "mcap", seconds=2.0, seed=20 + k)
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


def _run_killed(
    args: list[str], when: Callable[[], bool], extra_s: float, timeout: float = 120
) -> int | None:
    """Start ``rdbev ARGS`` and SIGKILL it ``extra_s`` after ``when()`` first holds (polled
    every few ms); the exit code if it finished first, else None."""
    proc = subprocess.Popen([*RDBEV, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + timeout
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            if when():
                time.sleep(extra_s)
                break
            time.sleep(0.003)
        if proc.poll() is not None:
            return proc.returncode
        return None
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()


def _names(folder: Path, pattern: str = "*") -> list[str]:
    try:
        return sorted(p.name for p in folder.glob(pattern))
    except OSError:
        return []


def _arrays(path: Path, labels: bool = False) -> dict[str, np.ndarray]:
    """Every array of every sequence, and the index (minus nothing: it is deterministic)."""
    ds = open_dataset(path)
    out: dict[str, np.ndarray] = {}
    for info in ds.sequences():
        seq = ds.sequence(info.id)
        for rel in SEQUENCE_ARRAYS:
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


def _ingest_moments(out: Path) -> list[tuple[str, Callable[[], bool]]]:
    """Moments of an ingest to kill it at: the dataset just created, a sequence half
    written (a temporary folder), one and then all three sequences complete (before or
    during finalize)."""
    seqs = out / "sequences"
    return [
        ("dataset created", lambda: (out / "zarr.json").is_file()),
        ("a sequence half written", lambda: bool(_names(seqs, ".tmp-*"))),
        ("one sequence complete", lambda: "a-000" in _names(seqs)),
        ("all sequences complete", lambda: "c-000" in _names(seqs)),
    ]


@pytest.mark.slow
def test_sigkilled_ingest_is_finished_by_a_rerun(inputs, reference, tmp_path) -> None:
    ref, _ = reference
    want = _arrays(ref)
    rng = np.random.default_rng(7)
    killed = []
    for trial in range(4):
        out = tmp_path / f"trial{trial}.zarr"
        what, when = _ingest_moments(out)[trial]
        if _run_killed(_ingest_args(inputs, out), when, float(rng.uniform(0, 0.05))) is None:
            killed.append(what)
        _assert_nothing_half_visible(out)
        if trial == 1:  # the rerun is killed too, half-way through a sequence again
            _run_killed(_ingest_args(inputs, out), _ingest_moments(out)[1][1], 0.01)
            _assert_nothing_half_visible(out)
        proc = _run(_ingest_args(inputs, out))
        assert proc.returncode == 0, proc.stderr
        assert hl.invoke(["validate", str(out)], expect=(0,))
        _assert_same(_arrays(out), want)
    assert len(killed) >= 3, f"only {killed} were interrupted; the others finished first"


def _labels_moments(out: Path) -> list[tuple[str, Callable[[], bool]]]:
    """Moments of ``rdbev labels`` to kill it at (labels of a sequence are written to a
    temporary group first, then renamed to ``labels/<res>``)."""
    seqs = out / "sequences"
    return [
        ("labels half written", lambda: bool(_names(seqs, "*/labels/.tmp-*"))),
        ("one sequence labelled", lambda: bool(_names(seqs, "*/labels/0.5"))),
        ("two sequences labelled", lambda: len(_names(seqs, "*/labels/0.5")) >= 2),
    ]


@pytest.mark.slow
def test_sigkilled_labels_are_finished_by_a_rerun(reference, tmp_path) -> None:
    ref, _ = reference
    labelled = tmp_path / "labelled.zarr"
    shutil.copytree(ref, labelled)
    proc = _run(["labels", str(labelled), "--res", "0.5"])
    assert proc.returncode == 0, proc.stderr
    want = _arrays(labelled, labels=True)
    rng = np.random.default_rng(8)
    killed = []
    for trial in range(3):
        out = tmp_path / f"trial{trial}.zarr"
        shutil.copytree(ref, out)
        what, when = _labels_moments(out)[trial]
        if (
            _run_killed(["labels", str(out), "--res", "0.5"], when, float(rng.uniform(0, 0.05)))
            is None
        ):
            killed.append(what)
        assert open_dataset(out).sequences()  # the dataset stays readable throughout
        for group in out.glob("sequences/*/labels/0.5"):  # published with their stats
            assert "stats" in (read_node_attrs(group) or {}), group
        proc = _run(["labels", str(out), "--res", "0.5"])
        assert proc.returncode == 0, proc.stderr
        assert hl.invoke(["validate", str(out)], expect=(0,))
        _assert_same(_arrays(out, labels=True), want)
    assert len(killed) >= 2, f"only {killed} were interrupted; the others finished first"


# -- ingest --append --replace killed at each step of its commit -------------------------------

# Run in a child: make the CALL-th call of MODULE.FUNCTION (whose first argument's name
# starts with PREFIX, when one is given) end the process at once, like a SIGKILL, BEFORE or
# AFTER it ran; then run the rdbev command line given after the five fields.
_CRASHING = """
import os, sys
from pathlib import Path
from rdbev_data.store import _fsops, _writer
module, name, when, prefix, call = sys.argv[1:6]
target = {"writer": _writer, "fsops": _fsops}[module]
real = getattr(target, name)
calls = []
def crashing(*args, **kwargs):
    if prefix and not Path(args[0]).name.startswith(prefix):
        return real(*args, **kwargs)
    calls.append(1)
    if len(calls) == int(call) and when == "before":
        os._exit(9)
    result = real(*args, **kwargs)
    if len(calls) == int(call):
        os._exit(9)
    return result
setattr(target, name, crashing)
from rdbev_cli.main import main
sys.argv = ["rdbev", *sys.argv[6:]]
main()
"""

# (the moment, where the child dies, whether `validate` passes there).  Between swapping
# the first sequence and consolidating the new record the sequences on disk and the record
# disagree on the replaced sequences' source (the data is the same): `validate` says so
# until the next ingest into the dataset finishes the commit.
_COMMIT_STEPS = [
    ("replacements staged, no journal yet", ("writer", "write_json", "before", "", 1), True),
    ("journal written, nothing swapped", ("writer", "move_in", "before", "", 1), True),
    ("one of two sequences swapped", ("writer", "move_in", "after", "", 1), False),
    ("swapped, its staging mark still in it", ("fsops", "exchange", "after", "", 1), False),
    ("all swapped, old record", ("writer", "_write_root_record", "before", "", 1), False),
    ("new record, stale metadata", ("writer", "consolidate", "before", "", 1), False),
    (
        "committed, staging folder left",
        ("writer", "remove_tree", "before", ".tmp-replace-", 2),
        True,
    ),
]


@pytest.fixture(scope="module")
def replace_base(inputs, tmp_path_factory) -> Path:
    """A dataset of the first two logs, to replace them in."""
    out = tmp_path_factory.mktemp("replace-base") / "base.zarr"
    proc = _run(
        [
            "ingest",
            *(str(inputs / n) for n in LOGS[:2]),
            "-o",
            str(out),
            "--rig",
            str(inputs / "rig.toml"),
        ]
    )
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.mark.slow
@pytest.mark.parametrize(
    ("moment", "crash", "valid"), _COMMIT_STEPS, ids=[s[0] for s in _COMMIT_STEPS]
)
def test_replace_killed_at_each_step_keeps_whole_sequences_and_a_rerun_finishes(
    inputs, replace_base, tmp_path, moment, crash, valid
) -> None:
    out = tmp_path / "ds.zarr"
    shutil.copytree(replace_base, out)
    old = {info.id: info.source for info in open_dataset(out).sequences()}
    frames = {k: v for k, v in _arrays(out).items() if not k.startswith("index/")}
    copies = _copies(inputs, tmp_path / "copy", LOGS[:2])
    args = [
        "ingest",
        *copies,
        "-o",
        str(out),
        "--rig",
        str(inputs / "rig.toml"),
        "--append",
        "--replace",
    ]
    child = subprocess.run(
        [sys.executable, "-c", _CRASHING, *(str(c) for c in crash), *args],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert child.returncode == 9, f"{moment}: the child did not die there: {child.stderr[-2000:]}"
    new = dict(zip(sorted(old), copies, strict=True))
    ds = open_dataset(out)
    assert sorted(info.id for info in ds.sequences()) == sorted(old)
    for seq_id in old:  # every sequence is there, whole: the old one or its replacement
        assert read_node_attrs(out / "sequences" / seq_id)["source"] in (
            old[seq_id],
            new[seq_id],
        )
    got = {k: v for k, v in _arrays(out).items() if not k.startswith("index/")}
    _assert_same(got, frames)
    problems = validate_dataset(out)
    if valid:
        assert problems == [], (moment, problems)
    else:
        assert problems and all(
            "source" in p or "consolidated metadata is stale" in p for p in problems
        ), (moment, problems)
    proc = _run(args)
    assert proc.returncode == 0, proc.stderr
    assert hl.invoke(["validate", str(out)], expect=(0,))
    assert {info.id: info.source for info in open_dataset(out).sequences()} == new
    _assert_same({k: v for k, v in _arrays(out).items() if not k.startswith("index/")}, frames)
    assert not [p.name for p in out.iterdir() if p.name.startswith((".tmp-", ".old-"))]


def test_move_in_without_an_atomic_swap_is_finished_by_a_repeat(tmp_path, monkeypatch) -> None:
    """Where the filesystem cannot swap two folders in one step, the old one is renamed
    aside first; stopped right then, repeating the move finishes it."""
    staged, final, trash = tmp_path / "staged", tmp_path / "final", tmp_path / "trash"
    for folder, name in ((staged, "new"), (final, "old")):
        folder.mkdir()
        (folder / name).touch()
    (staged / _fsops.STAGED_MARK).touch()
    monkeypatch.setattr(_fsops, "exchange", lambda a, b: False)
    real_rename = os.rename

    def rename_once(src, dst):
        monkeypatch.setattr(_fsops.os, "rename", _crash)
        real_rename(src, dst)

    def _crash(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(_fsops.os, "rename", rename_once)
    with pytest.raises(KeyboardInterrupt):
        _fsops.move_in(staged, final, trash)
    assert not final.exists() and (trash / "old").exists()
    monkeypatch.setattr(_fsops.os, "rename", real_rename)
    _fsops.move_in(staged, final, trash)
    assert sorted(p.name for p in final.iterdir()) == ["new"] and not staged.exists()
    _fsops.move_in(staged, final, trash)  # once more: nothing left to do
    assert sorted(p.name for p in final.iterdir()) == ["new"]


def test_move_in_swaps_in_one_step_where_the_filesystem_can(tmp_path) -> None:
    staged, final = tmp_path / "staged", tmp_path / "final"
    for folder, name in ((staged, "new"), (final, "old")):
        folder.mkdir()
        (folder / name).touch()
    (staged / _fsops.STAGED_MARK).touch()
    if not _fsops.exchange(tmp_path / "staged", tmp_path / "final"):
        pytest.skip("this filesystem cannot swap two folders in one step")
    _fsops.exchange(tmp_path / "staged", tmp_path / "final")  # back as it was
    _fsops.move_in(staged, final, tmp_path / "trash")
    assert sorted(p.name for p in final.iterdir()) == ["new"]
    assert sorted(p.name for p in staged.iterdir()) == ["old"]  # the old one, unmarked
    assert not (tmp_path / "trash").exists()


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
    # the line names the file being written (under the dataset) and says what to do
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"error: {out}/") and ": No space left on device; free space" in line
    assert line.endswith("then rerun the same command")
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


def _read_everything(path: Path) -> tuple[tuple[str, str], ...]:
    """(id, source) of every sequence, after reading each of its frames."""
    ds = open_dataset(path)
    ids = []
    for info in ds.sequences():
        seq = ds.sequence(info.id)
        assert seq.radar_time_ns.shape == (info.n_frames,)
        for k in range(seq.n_frames):
            seq.cube(k)
            seq.points(k)
        ids.append((info.id, info.source))
    return tuple(ids)


def _copies(inputs: Path, folder: Path, names: tuple[str, ...]) -> list[str]:
    """The logs ``names`` (same SHA-256) under ``folder``: re-ingesting them replaces."""
    folder.mkdir()
    for name in names:
        shutil.copyfile(inputs / name, folder / name)
    return [str(folder / name) for name in names]


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["append", "rerun", "replace"])
def test_reader_sees_old_or_new_complete_state_while_ingest_writes(
    inputs, reference, tmp_path, mode
) -> None:
    """A reader opening the dataset again and again sees the old or the new complete
    state; one opened before the run (``held``) keeps reading whole frames throughout."""
    ref, _ = reference
    ds_path = tmp_path / "live.zarr"
    rig = str(inputs / "rig.toml")
    if mode == "replace":
        first = ["ingest", str(inputs / LOGS[0]), "-o", str(ds_path), "--rig", rig]
        assert _run(first).returncode == 0
        copies = _copies(inputs, tmp_path / "copy", LOGS[:1])
        args = ["ingest", *copies, "-o", str(ds_path), "--rig", rig, "--append", "--replace"]
    elif mode == "append":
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
    held = open_dataset(ds_path).sequence(before[0][0])
    want = [held.cube(k) for k in range(held.n_frames)]
    proc = subprocess.Popen([*RDBEV, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    states: dict[tuple[tuple[str, str], ...], int] = {}
    failures: list[str] = []
    while proc.poll() is None:
        try:
            state = _read_everything(ds_path)
            states[state] = states.get(state, 0) + 1
            np.testing.assert_array_equal(held.cube(len(want) - 1), want[-1])
        except (RdbevError, AssertionError) as exc:
            failures.append(f"{type(exc).__name__}: {exc}")
    _, err = proc.communicate()
    assert proc.returncode == 0, err.decode()
    after = _read_everything(ds_path)
    assert failures == [], failures[:3]
    assert set(states) <= {before, after}, states
    assert sum(states.values()) >= 3, "the reader hardly ran; the test proves nothing"
    for k, cube in enumerate(want):
        np.testing.assert_array_equal(held.cube(k), cube)
    if mode == "append":
        assert len(after) == 3 and len(before) == 1
    if mode == "replace":
        assert before == (("a-000", str(inputs / LOGS[0])),) and after == (("a-000", copies[0]),)
    with contextlib.suppress(FileNotFoundError):
        assert not [p for p in (ds_path / "sequences").iterdir() if p.name.startswith(".tmp-")]
