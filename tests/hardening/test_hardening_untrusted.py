"""Datasets from other teams are untrusted: ids that would leave the dataset folder are
refused, nothing is unpickled or evaluated, and sizes in records and array metadata are
checked before anything is allocated (readers and ``rdbev validate``)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import support.hardening as hl

from rdbev_data.config import SplitConfig, SyncConfig
from rdbev_data.errors import DatasetError, LabelError
from rdbev_data.store import DatasetWriter, open_dataset, validate_dataset, write_labels

REPO = Path(__file__).resolve().parents[2]
SEQ = "log-000"
ESCAPES = ["../escape", "/etc/passwd", "a/../../b", "..", ".hidden", "a\\b", "x" * 300, ""]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A small finalized dataset with labels at 0.5 m."""
    root = tmp_path_factory.mktemp("untrusted")
    log = hl.write_log(root / "log.mcap", "mcap", seconds=0.5, seed=2)
    rig = hl.write_rig(root / "rig.toml")
    out = root / "ds.zarr"
    hl.invoke(["ingest", str(log.path), "-o", str(out), "--rig", str(rig)], expect=(0,))
    hl.invoke(["labels", str(out), "--res", "0.5"], expect=(0,))
    return out


def tampered(src: Path, dst: Path, rel: str, edit: Callable[[dict[str, Any]], None]) -> Path:
    """A copy of the dataset with the metadata of node ``rel`` edited, on disk and in
    the consolidated metadata of the root (a careful attacker edits both)."""
    shutil.copytree(src, dst)
    node = dst / rel / "zarr.json" if rel else dst / "zarr.json"
    meta = json.loads(node.read_text())
    edit(meta)
    node.write_text(json.dumps(meta))
    root = json.loads((dst / "zarr.json").read_text())
    copy = root.get("consolidated_metadata", {}).get("metadata", {}).get(rel)
    if copy is not None:
        edit(copy)
    elif rel == "":
        root = meta
    (dst / "zarr.json").write_text(json.dumps(root))
    return dst


def _set_id(value: str) -> Callable[[dict[str, Any]], None]:
    def edit(meta: dict[str, Any]) -> None:
        meta["attributes"]["rdbev"]["sequences"][0]["id"] = value

    return edit


@pytest.mark.parametrize("bad_id", ESCAPES)
def test_sequence_ids_leaving_the_dataset_are_refused(dataset, tmp_path, bad_id) -> None:
    ds_path = tampered(dataset, tmp_path / "ds.zarr", "", _set_id(bad_id))
    with pytest.raises(DatasetError, match=r"(invalid sequence id|malformed)"):
        open_dataset(ds_path)
    problems = validate_dataset(ds_path, check_data=False)
    assert problems
    result = hl.invoke(["validate", str(ds_path)], expect=(1,))
    assert "invalid" in result.stdout
    hl.invoke(["info", str(ds_path)], expect=(1,))


@pytest.mark.parametrize("bad_id", ESCAPES)
def test_readers_and_writers_refuse_escaping_ids(dataset, tmp_path, bad_id) -> None:
    ds = open_dataset(dataset)
    with pytest.raises(DatasetError, match="invalid sequence id"):
        ds.sequence(bad_id)
    with pytest.raises(DatasetError, match="invalid sequence id"):
        write_labels(dataset, bad_id, "0.5", [], {}, overwrite=False)
    writer = DatasetWriter(
        tmp_path / "new.zarr",
        rig=hl.small_rig(),
        sync=SyncConfig(),
        split=SplitConfig(),
        sources=[],
    )
    with pytest.raises(DatasetError, match="invalid sequence id"):
        writer.sequence_writer(bad_id, source="x")
    assert not (tmp_path / "escape").exists() and not (tmp_path.parent / "escape").exists()


@pytest.mark.parametrize("key", ["../../x", "/tmp/x", "0.5/../../x", ".tmp-0.5", "1e-1", "nan"])
def test_label_keys_leaving_the_sequence_are_refused(dataset, key) -> None:
    with pytest.raises(LabelError, match="invalid label"):
        write_labels(dataset, SEQ, key, [], {}, overwrite=False)
    with pytest.raises(LabelError, match="invalid label resolution"):
        open_dataset(dataset).sequence(SEQ).labels(key if key != "1e-1" else "../0.1")


def test_index_naming_an_escaping_sequence_is_a_problem(dataset, tmp_path) -> None:
    import pyarrow.parquet as pq

    ds_path = tmp_path / "ds.zarr"
    shutil.copytree(dataset, ds_path)
    table = pq.read_table(ds_path / "index.parquet")
    ids = table.column("sequence_id").to_pylist()
    ids[0] = "../../etc"
    col = table.schema.get_field_index("sequence_id")
    table = table.set_column(col, "sequence_id", [ids])
    pq.write_table(table, ds_path / "index.parquet")
    assert any("index" in p for p in validate_dataset(ds_path, check_data=False))
    with pytest.raises(DatasetError):
        open_dataset(ds_path).index()


# -- no pickle, no eval --------------------------------------------------------------------

_FORBIDDEN = {
    "pickle": re.compile(
        r"\bimport\s+(c?pickle|dill|cloudpickle|shelve|marshal)\b|\bpickle\.loads?\("
    ),
    "allow_pickle=True": re.compile(r"allow_pickle\s*=\s*True"),
    "eval/exec": re.compile(r"(?<![\w.])(eval|exec)\("),
    "yaml.load": re.compile(r"\byaml\.(load|unsafe_load|full_load)\("),
    "torch.load without weights_only=True": re.compile(
        r"torch\.load\((?![^)]*weights_only\s*=\s*True)"
    ),
    "np.load with pickles": re.compile(r"np\.load\([^)]*allow_pickle\s*=\s*True"),
}


def test_no_pickle_or_code_execution_in_the_package() -> None:
    files = sorted((REPO / "rdbev_data").rglob("*.py")) + sorted((REPO / "cli").rglob("*.py"))
    assert len(files) > 50
    found = []
    for path in files:
        text = path.read_text("utf-8")
        for what, pattern in _FORBIDDEN.items():
            for m in pattern.finditer(text):
                line = text.count("\n", 0, m.start()) + 1
                found.append(f"{path.relative_to(REPO)}:{line}: {what}: {m.group(0)!r}")
    assert found == []


def test_the_grep_finds_what_it_looks_for() -> None:
    bad = "import pickle\nx = eval('1')\nnp.load(f, allow_pickle=True)\ntorch.load(p)\n"
    hits = {what for what, pattern in _FORBIDDEN.items() if pattern.search(bad)}
    assert hits == {
        "pickle",
        "eval/exec",
        "allow_pickle=True",
        "np.load with pickles",
        "torch.load without weights_only=True",
    }
    ok = "model.eval()\ntorch.load(p, map_location='cpu', weights_only=True)\n"
    assert not any(pattern.search(ok) for pattern in _FORBIDDEN.values())


# -- oversized shapes: refused before allocating ----------------------------------------------

_CUBE = f"sequences/{SEQ}/radar/cube"
_POINTS = f"sequences/{SEQ}/lidar/points"
_OFFSETS = f"sequences/{SEQ}/lidar/offsets"
_LABELS = f"sequences/{SEQ}/labels/0.5/state"


def _shape(value: list[int]) -> Callable[[dict[str, Any]], None]:
    def edit(meta: dict[str, Any]) -> None:
        meta["shape"] = value

    return edit


def _record_frames(meta: dict[str, Any]) -> None:
    meta["attributes"]["rdbev"]["sequences"][0]["n_frames"] = 10**12


def _cases(n: int, n_points: int) -> dict[str, tuple[str, Callable[[dict[str, Any]], None]]]:
    return {
        "cube frame of 5 PiB": (_CUBE, _shape([n, 64, 1024, 65536, 65536, 2])),
        "cube with 10^12 frames": (_CUBE, _shape([10**12, 2, 8, 16, 8, 2])),
        "label grid of 10^12 cells": (_LABELS, _shape([n, 10**6, 10**6])),
        "10^13 points": (_POINTS, _shape([10**13, 4])),
        "points with 10^6 fields": (_POINTS, _shape([n_points, 10**6])),
        "record says 10^12 frames": ("", _record_frames),
    }


_CHILD = textwrap.dedent(
    """
    import json, resource, sys
    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))
    from rdbev_data.errors import RdbevError
    from rdbev_data.store import open_dataset, validate_dataset
    out = {}
    for path in json.loads(sys.argv[1]):
        try:
            ds = open_dataset(path)
            for info in ds.sequences():
                seq = ds.sequence(info.id)
                seq.radar_time_ns, seq.lidar_time_ns
                for k in range(seq.n_frames):
                    seq.cube(k), seq.points(k)
                    seq.labels("0.5")[k]
            read = "read"
        except RdbevError as exc:
            read = "refused: " + str(exc)
        except BaseException as exc:
            read = "CRASH " + type(exc).__name__ + ": " + str(exc)[:200]
        try:
            problems = validate_dataset(path)
            valid = "problems: " + " | ".join(problems)
        except RdbevError as exc:
            valid = "refused: " + str(exc)
        except BaseException as exc:
            valid = "CRASH " + type(exc).__name__ + ": " + str(exc)[:200]
        out[path] = [read, valid]
    print(json.dumps(out))
    """
)


def test_oversized_shapes_are_refused_before_allocating(dataset, tmp_path) -> None:
    """Readers and the validator run in a child limited to 4 GiB of address space: an
    attempt to allocate what the tampered metadata claims would crash it there."""
    ds = open_dataset(dataset)
    seq = ds.sequence(SEQ)
    cases = _cases(seq.n_frames, seq.array("lidar/points").shape[0])
    paths = {
        name: str(tampered(dataset, tmp_path / f"case{k}.zarr", rel, edit))
        for k, (name, (rel, edit)) in enumerate(cases.items())
    }
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, json.dumps(list(paths.values()))],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads(proc.stdout.strip().splitlines()[-1])
    for name, path in paths.items():
        read, valid = results[path]
        assert read.startswith("refused: "), f"{name}: reader: {read}"
        assert valid.startswith(("problems: ", "refused: ")) and "CRASH" not in valid, (
            f"{name}: validate: {valid}"
        )
        assert valid != "problems: ", f"{name}: validate found nothing"


def test_validate_cli_on_an_oversized_cube_is_one_clean_report(dataset, tmp_path) -> None:
    ds_path = tampered(dataset, tmp_path / "ds.zarr", _CUBE, _shape([5, 64, 1024, 65536, 65536, 2]))
    result = hl.invoke(["validate", str(ds_path)], expect=(1,))
    assert re.search(r"radar/cube: not read: shape .* needs \d+ bytes per shard", result.stdout)


def test_offsets_claiming_a_huge_frame_are_refused(dataset, tmp_path) -> None:
    """Offsets consistent with a points array of 10^13 rows: the reader refuses the frame
    by the per-frame limit instead of reading 160 TB."""
    ds_path = tampered(dataset, tmp_path / "ds.zarr", _POINTS, _shape([10**13, 4]))
    reader = open_dataset(ds_path).sequence(SEQ)
    with pytest.raises(DatasetError, match=r"lidar/offsets are not 0\.\.10000000000000"):
        reader.points(0)
    assert np.asarray(reader.lidar_time_ns).size == reader.n_frames
