"""Reading a dataset from S3 (s3fs against a real moto S3 server on 127.0.0.1): the
results must equal the local ones, and opening costs a few requests."""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli
from support.s3 import BUCKET, KEY, SECRET, RequestLog, bucket_options, moto_s3
from support.store import flip_byte_in_chunk, frame

from rdbev_data.errors import DatasetError, DatasetNotFoundError
from rdbev_data.eval import run_baseline
from rdbev_data.store import (
    DatasetCorruptError,
    dataset_summary,
    open_dataset,
    parse_storage_options,
    validate_dataset,
)

pytest.importorskip("s3fs")
pytest.importorskip("moto.server")


@dataclass
class S3:
    endpoint: str
    local: Path
    log: RequestLog
    options: list[str] = field(default_factory=list)

    def url(self, name: str) -> str:
        return f"s3://{BUCKET}/{name}"

    def storage_options(self) -> dict:
        return parse_storage_options(self.options)


@pytest.fixture(scope="module")
def s3(good_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[S3]:
    """A moto S3 server holding ds.zarr, bad.zarr (one flipped byte) and preds.zarr
    (range-energy predictions for ds.zarr); ``local`` holds the same three folders."""
    local = tmp_path_factory.mktemp("s3-local")
    shutil.copytree(good_dataset, local / "ds.zarr")
    shutil.copytree(good_dataset, local / "bad.zarr")
    flip_byte_in_chunk(local / "bad.zarr/sequences/drive-0000/radar/cube/c/0/0/0/0/0/0", 5, 16)
    run_baseline(local / "ds.zarr", 5.0, "range-energy", local / "preds.zarr", split="all")
    log = RequestLog()
    with moto_s3(local, ["ds.zarr", "bad.zarr", "preds.zarr"], log) as endpoint:
        yield S3(endpoint, local, log, bucket_options(endpoint))


@pytest.fixture
def no_aws_credentials(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """No credentials from the environment or ~/.aws, and no instance-metadata lookup
    (which would leave 127.0.0.1)."""
    for name in ("AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY", "AWS_SESSION_TOKEN", "AWS_PROFILE"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("AWS_SHARED_CREDENTIALS_FILE", str(tmp_path / "none"))
    monkeypatch.setenv("AWS_CONFIG_FILE", str(tmp_path / "none"))
    monkeypatch.setenv("AWS_EC2_METADATA_DISABLED", "true")


def s3_options(s3: S3) -> list[str]:
    return [arg for option in s3.options for arg in ("--storage-option", option)]


def invoke(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(cli, list(args))
    return result.exit_code, result.output


def without_location(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "location"}


def test_storage_options_are_typed_for_s3fs(s3: S3) -> None:
    options = s3.storage_options()
    assert options == {"endpoint_url": s3.endpoint, "key": KEY, "secret": SECRET}
    assert parse_storage_options(["anon=true", 'key="123"', "client_kwargs={}"]) == {
        "anon": True,
        "key": "123",
        "client_kwargs": {},
    }


@pytest.mark.timeout(120)
def test_s3_read_equals_local(s3: S3) -> None:
    before = s3.log.count(f"/{BUCKET}/ds.zarr")
    ds = open_dataset(s3.url("ds.zarr"), s3.storage_options())
    ds.index()
    # range probe, HEAD + GET zarr.json (consolidated), HEAD + GET index.parquet
    assert s3.log.count(f"/{BUCKET}/ds.zarr") - before == 5
    local = open_dataset(s3.local / "ds.zarr")
    assert without_location(dataset_summary(ds)) == without_location(dataset_summary(local))
    assert ds.index().equals(local.index())
    reader = ds.sequence("drive-0000")
    np.testing.assert_array_equal(reader.cube(17), frame(0, 17)["cube"])
    np.testing.assert_array_equal(reader.points(3), frame(0, 3)["points"])
    np.testing.assert_array_equal(
        np.asarray(reader.labels("5.0")), np.asarray(local.sequence("drive-0000").labels("5.0"))
    )
    assert validate_dataset(s3.url("ds.zarr"), s3.storage_options()) == []
    bad_remote = validate_dataset(s3.url("bad.zarr"), s3.storage_options())
    assert bad_remote == validate_dataset(s3.local / "bad.zarr") and len(bad_remote) == 1
    with pytest.raises(DatasetCorruptError, match="radar/cube frame 5 is corrupt"):
        open_dataset(s3.url("bad.zarr"), s3.storage_options()).sequence("drive-0000").cube(5)


@pytest.mark.timeout(120)
def test_s3_cli_info_validate_eval(s3: S3) -> None:
    code, remote = invoke("info", s3.url("ds.zarr"), "--json", "-", *s3_options(s3))
    assert code == 0, remote
    code, local = invoke("info", str(s3.local / "ds.zarr"), "--json", "-")
    assert code == 0
    assert remote.replace(s3.url("ds.zarr"), "X") == local.replace(str(s3.local / "ds.zarr"), "X")

    assert invoke("validate", s3.url("ds.zarr"), *s3_options(s3))[0] == 0
    code, out = invoke("validate", s3.url("bad.zarr"), *s3_options(s3))
    assert code == 1 and "radar/cube: frame 5 (chunk 5): crc32c checksum mismatch" in out

    scoring = ["--res", "5.0", "--split", "all", "--json", "-"]
    code, remote = invoke(
        "eval", s3.url("ds.zarr"), s3.url("preds.zarr"), *scoring, *s3_options(s3)
    )
    assert code == 0, remote
    code, local = invoke("eval", str(s3.local / "ds.zarr"), str(s3.local / "preds.zarr"), *scoring)
    assert code == 0
    assert json.loads(remote) == json.loads(local) and json.loads(local)["frames"] == 25


@pytest.mark.timeout(120)
def test_s3_torch_dataset_with_a_worker(s3: S3) -> None:
    torch = pytest.importorskip("torch")
    from rdbev_data.model import RdBevFrames

    remote = RdBevFrames(s3.url("ds.zarr"), "val", 5.0, storage_options=s3.storage_options())
    local = RdBevFrames(s3.local / "ds.zarr", "val", 5.0)
    loader = torch.utils.data.DataLoader(remote, batch_size=None, num_workers=1)
    items = list(loader)  # the worker process opens its own S3 session
    assert len(items) == len(local) == 5
    for i, item in enumerate(items):
        want = local[i]
        assert set(item) == set(want)
        for key in want:
            torch.testing.assert_close(item[key], want[key], rtol=0, atol=0)


@pytest.mark.timeout(120)
def test_s3_errors(s3: S3, no_aws_credentials: None) -> None:
    options = s3.storage_options()
    with pytest.raises(DatasetNotFoundError, match=f"no dataset at 's3://{BUCKET}/nothing.zarr'"):
        open_dataset(s3.url("nothing.zarr"), options)
    with pytest.raises(DatasetNotFoundError, match="no dataset at 's3://no-such-bucket/ds.zarr'"):
        open_dataset("s3://no-such-bucket/ds.zarr", options)
    endpoint_only = {"endpoint_url": s3.endpoint}
    with pytest.raises(DatasetError, match="Unable to locate credentials; pass credentials"):
        open_dataset(s3.url("ds.zarr"), endpoint_only)
    with pytest.raises(DatasetError, match=r"access denied \(Forbidden\); check the credentials"):
        open_dataset(s3.url("ds.zarr"), {**endpoint_only, "anon": True})
    with pytest.raises(DatasetError, match=r"check the storage options \['endpoint_url', 'kee'"):
        open_dataset(s3.url("ds.zarr"), {**endpoint_only, "kee": KEY})
    code, out = invoke("info", s3.url("ds.zarr"), "--storage-option", f"endpoint_url={s3.endpoint}")
    assert code == 1 and out.startswith("error: cannot read 's3://") and out.count("\n") == 1
    code, out = invoke("validate", s3.url("nothing.zarr"), *s3_options(s3))
    assert code == 1 and "error: no dataset at" in out
