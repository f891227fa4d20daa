"""The JSON Schemas: valid draft 2020-12, shipped in rdbev_schemas, and what they refuse."""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import pytest
from jsonschema import Draft202012Validator

from rdbev_data.errors import DatasetError
from rdbev_data.store import consolidate, load_schema, open_dataset
from rdbev_data.store._index import index_schema
from rdbev_data.store._schemas import SCHEMA_NAMES, schema_problems


@pytest.mark.parametrize("name", SCHEMA_NAMES)
def test_schemas_are_valid_draft_2020_12(name: str) -> None:
    schema = load_schema(name)
    Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert importlib.resources.files("rdbev_schemas").joinpath(f"{name}.schema.json").is_file()


def test_unknown_schema() -> None:
    with pytest.raises(ValueError, match="unknown schema 'nope'; known: dataset, sequence"):
        load_schema("nope")


def test_index_schema_types() -> None:
    assert [str(f.type) for f in index_schema()] == [
        "int64", "string", "int64", "string", "int64", "int64", "int64", "uint32", "int64", "string",
    ]  # fmt: skip


def test_records_of_a_good_dataset_pass_and_broken_ones_fail(good_dataset: Path) -> None:
    ds = open_dataset(good_dataset)
    assert schema_problems(ds.record, "dataset", "root") == []
    seq = ds.sequence("drive-0000")
    assert schema_problems(seq.attrs, "sequence", "seq") == []
    assert schema_problems(seq.label_attrs("5.0"), "labels", "labels") == []
    broken = dict(seq.attrs, n_frames=0, cube_shape=[2, 8, 16, 8, 3], split="../x")
    problems = schema_problems(broken, "sequence", "seq")
    assert [p.split(":")[1].strip() for p in problems] == ["cube_shape/4", "n_frames", "split"]
    unfinished = {k: v for k, v in ds.record.items() if k not in ("frames", "sequences")}
    assert any(
        "'frames' is a required property" in p for p in schema_problems(unfinished, "dataset", "r")
    )


@pytest.mark.parametrize(
    ("url", "message"),
    [
        # s3fs is a test dependency: S3 errors are in test_store_s3.py.
        ("gs://bucket/d.zarr", "install the fsspec back-end for this protocol.*gcsfs"),
        ("foo://host/d.zarr", "Protocol not known: foo"),
    ],
)
def test_urls_without_a_backend(url: str, message: str) -> None:
    with pytest.raises(DatasetError, match=message):
        open_dataset(url)


def test_consolidate_needs_a_local_dataset(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no dataset at"):
        consolidate(tmp_path / "none.zarr")
    with pytest.raises(DatasetError, match="only local datasets can be written"):
        consolidate("https://host/d.zarr")
