"""Errors of `export_dataset` and `rdbev export` (one line, exit code 1)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import zarr
from click.testing import CliRunner
from rdbev_cli.main import cli
from support.export import children, open_copy

from rdbev_data.errors import DatasetError, DatasetNotFoundError, LabelError
from rdbev_data.export import export_dataset


def run(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(cli, ["export", *args])
    return result.exit_code, result.output


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        (
            {"sequences": ["a", "zz"]},
            DatasetError,
            r"no sequence 'zz' in .*; known sequences: a, b, c",
        ),
        ({"sequences": "a"}, DatasetError, r"sequences must be a list of ids, got the text 'a'"),
        ({"sequences": []}, DatasetError, r"the selection is empty"),
        (
            {"split": "test"},
            DatasetError,
            r"no sequences in split 'test'; the dataset has the splits \['train', 'val'\]",
        ),
        (
            {"split": "val", "sequences": ["a"]},
            DatasetError,
            r"sequence 'a' is in split 'train', not 'val'",
        ),
        (
            {"resolutions": ["4.0"]},
            LabelError,
            r"no labels at resolution '4.0' for sequence 'c' \(it has \['5.0'\]\)",
        ),
        (
            {"resolutions": ["0.35"], "split": "val"},
            LabelError,
            r"no labels at resolution '0.35' for sequence 'b'",
        ),
        ({"resolutions": ["fine"]}, LabelError, r"invalid label resolution 'fine'"),
        ({"zarr_format": 4}, DatasetError, r"zarr_format 4 is not supported: use 2 or 3"),
    ],
)
def test_selection_errors(
    source_dataset: Path, tmp_path: Path, kwargs: dict, error: type, match: str
) -> None:
    out = tmp_path / "copy.zarr"
    with pytest.raises(error, match=match):
        export_dataset(source_dataset, out, **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_output_errors(source_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "copy.zarr"
    export_dataset(source_dataset, out, sequences=["b"])
    with pytest.raises(DatasetError, match=r"copy.zarr' already exists; pass --overwrite"):
        export_dataset(source_dataset, out, sequences=["b"])
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(
        DatasetError, match=r"exists and is not an earlier rdbev export; refusing to replace it"
    ):
        export_dataset(source_dataset, other, overwrite=True)
    # A dataset that is not an export is not replaced either (it may be the only copy).
    with pytest.raises(DatasetError, match=r"not an earlier rdbev export"):
        export_dataset(source_dataset, _plain_v3_group(tmp_path / "plain.zarr"), overwrite=True)
    assert (other / "notes.txt").read_text() == "keep me"
    with pytest.raises(DatasetError, match=r"overlaps the dataset"):
        export_dataset(source_dataset, source_dataset / "sub.zarr")
    with pytest.raises(DatasetError, match=r"overlaps the dataset"):
        export_dataset(source_dataset, source_dataset, overwrite=True)
    with pytest.raises(DatasetError, match=r"export writes local folders only"):
        export_dataset(source_dataset, "s3://bucket/copy.zarr")
    with pytest.raises(DatasetNotFoundError, match=r"no dataset at"):
        export_dataset(tmp_path / "missing.zarr", tmp_path / "out.zarr")


def _plain_v3_group(path: Path) -> Path:
    zarr.open_group(path, mode="w", zarr_format=3).attrs["rdbev"] = {"format": "rdbev-dataset"}
    return path


def test_cli_export(source_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "copy.zarr"
    code, text = run(
        str(source_dataset),
        "-o",
        str(out),
        "--zarr-format",
        "2",
        "--sequences",
        "a, c",
        "--res",
        "5",
    )
    assert code == 0, text
    assert (
        text.startswith("exported 2 sequence(s), 24 frames, labels ['5.0'] to ")
        and "(Zarr v2," in text
    )
    assert children(open_copy(out), "sequences") == ["a", "c"]
    code, text = run(
        str(source_dataset),
        "-o",
        str(out),
        "--split",
        "val",
        "--no-labels",
        "--overwrite",
        "--json",
        "-",
    )
    assert code == 0, text
    report = json.loads(text)
    assert (
        report["sequences"] == ["b"]
        and report["resolutions"] == {"b": []}
        and report["zarr_format"] == 2
    )
    code, text = run(
        str(source_dataset), "-o", str(tmp_path / "v3.zarr"), "--zarr-format", "3", "--split", "val"
    )
    assert code == 0 and "(Zarr v3," in text


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--sequences", "a,nope"], "error: no sequence 'nope' in "),
        (["--res", "4.0"], "error: no labels at resolution '4.0' for sequence 'c'"),
        (["--sequences", ","], "error: the selection is empty"),
    ],
)
def test_cli_one_line_errors(
    source_dataset: Path, tmp_path: Path, args: list[str], match: str
) -> None:
    code, text = run(str(source_dataset), "-o", str(tmp_path / "copy.zarr"), *args)
    assert (
        code == 1 and text.startswith(match) and text.count("\n") == 1 and "Traceback" not in text
    )


def test_cli_split_names(source_dataset: Path, tmp_path: Path) -> None:
    # the split names of every command: train, val, all (the default: every sequence)
    code, text = run(str(source_dataset), "-o", str(tmp_path / "copy.zarr"), "--split", "test")
    assert code == 2 and "'test' is not one of 'train', 'val', 'all'" in text
    code, text = run(str(source_dataset), "-o", str(tmp_path / "all.zarr"), "--split", "all")
    assert code == 0 and text.startswith("exported 3 sequence(s), 28 frames")


def test_cli_existing_output(source_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "copy.zarr"
    out.mkdir()
    (out / "data.bin").write_bytes(b"x")
    code, text = run(str(source_dataset), "-o", str(out))
    assert (
        code == 1
        and text
        == f"error: {str(out)!r} already exists; pass --overwrite (overwrite=True) to replace it\n"
    )
    code, text = run(str(source_dataset), "-o", str(out), "--overwrite")
    assert code == 1 and "is not an earlier rdbev export" in text and text.count("\n") == 1


def test_cli_usage_and_help(source_dataset: Path, tmp_path: Path) -> None:
    code, text = run(
        str(source_dataset), "-o", str(tmp_path / "c.zarr"), "--res", "5", "--no-labels"
    )
    assert code == 2 and "give --res or --no-labels, not both" in text
    code, text = run(str(source_dataset), "-o", str(tmp_path / "c.zarr"), "--zarr-format", "4")
    assert code == 2 and "'4' is not one of '2', '3'" in text
    code, text = run("--help")
    assert code == 0 and "Example: rdbev export" in text and "no crc32c codec" in text
