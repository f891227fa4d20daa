"""ingest and labels through a real Dask cluster equal a serial run."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "ingest"))

from ingest_logs import small_rig, write_log  # noqa: E402

from rdbev_data.ingest import IngestOptions, ingest  # noqa: E402
from rdbev_data.labels import build_labels  # noqa: E402
from rdbev_data.store import open_dataset, validate_dataset  # noqa: E402


def _content(path: Path) -> dict[str, object]:
    ds = open_dataset(path)
    out: dict[str, object] = {"index": ds.index().to_pylist()}
    for info in ds.sequences():
        seq = ds.sequence(info.id)
        out[f"{info.id}/split"] = info.split
        out[f"{info.id}/cube"] = seq.cubes(0, seq.n_frames)
        out[f"{info.id}/points"] = [seq.points(i) for i in range(seq.n_frames)]
        out[f"{info.id}/labels"] = np.asarray(seq.labels("2.0")[:])
        out[f"{info.id}/stats"] = seq.label_attrs("2.0").get("stats")
    return out


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_ingest_and_labels_on_dask_equal_serial(tmp_path, dask_cluster, monkeypatch) -> None:
    logs = [write_log(tmp_path / f"d{i}.mcap", "mcap", seconds=1.0, seed=i).path for i in range(3)]
    serial, dask = tmp_path / "serial.zarr", tmp_path / "dask.zarr"
    ingest(logs, serial, IngestOptions(rig=small_rig()))
    build_labels(serial, 2.0)
    report = ingest(logs, dask, IngestOptions(rig=small_rig(), scheduler=dask_cluster.address))
    assert report.frames == 30
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", dask_cluster.address)
    build_labels(dask, 2.0)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS")
    assert validate_dataset(dask) == []
    a, b = _content(serial), _content(dask)
    assert a.keys() == b.keys()
    for key, value in a.items():
        if key.endswith(("/cube", "/labels")):
            np.testing.assert_array_equal(value, b[key])
        elif key.endswith("/points"):
            for x, y in zip(value, b[key], strict=True):  # type: ignore[call-overload]
                np.testing.assert_array_equal(x, y)
        elif key.endswith("/stats"):
            drop = {"seconds"}
            assert {k: v for k, v in value.items() if k not in drop} == {  # type: ignore[union-attr]
                k: v
                for k, v in b[key].items()
                if k not in drop  # type: ignore[union-attr]
            }
        else:
            assert value == b[key], key
