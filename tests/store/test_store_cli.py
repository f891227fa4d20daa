"""`rdbev info` and `rdbev validate` through click's CliRunner."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from click.testing import CliRunner
from rdbev_cli.main import cli
from support.store import flip_byte_in_chunk


def run(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(cli, list(args))
    return result.exit_code, result.output


def test_info_text(good_dataset: Path) -> None:
    code, out = run("info", str(good_dataset))
    assert code == 0
    assert "rdbev-dataset 1.0" in out and "25 in 2 sequences" in out
    assert "train       20 frames, 1 sequences" in out and "labels      5.0" in out


def test_info_json(good_dataset: Path, tmp_path: Path) -> None:
    code, out = run("info", str(good_dataset), "--json", "-")
    assert code == 0
    info = json.loads(out)
    assert info["format_version"] == "1.0" and info["frames"] == 25
    assert info["splits"] == {"train": 20, "val": 5} and info["labels"] == ["5.0"]
    assert [(s["id"], s["split"], s["frames"]) for s in info["sequences"]] == [
        ("drive-0000", "train", 20),
        ("drive-0001", "val", 5),
    ]
    code, out = run("info", str(good_dataset), "--json", str(tmp_path / "info.json"))
    assert code == 0 and json.loads((tmp_path / "info.json").read_text()) == info
    assert "rdbev-dataset 1.0" in out  # the text still goes to stdout
    card = tmp_path / "CARD.md"
    code, out = run("info", str(good_dataset), "--json", "-", "--markdown", "-o", str(card))
    assert code == 0 and json.loads(out) == info and card.read_text().startswith("# good.zarr")


def test_info_json_flag_of_0_1(good_dataset: Path, tmp_path: Path) -> None:
    # the old flag spellings: `--json` (JSON on stdout), `--json -o FILE` (JSON to FILE)
    deprecated = ["warning: --json without a value is deprecated; use --json - (removed in 0.3)"]
    info = json.loads(CliRunner().invoke(cli, ["info", str(good_dataset), "--json", "-"]).stdout)
    result = CliRunner().invoke(cli, ["info", str(good_dataset), "--json"])
    assert result.exit_code == 0 and json.loads(result.stdout) == info
    assert result.stderr.splitlines() == deprecated
    path = tmp_path / "info.json"
    result = CliRunner().invoke(cli, ["info", str(good_dataset), "--json", "-o", str(path)])
    assert result.exit_code == 0 and result.stdout == "" and json.loads(path.read_text()) == info
    assert result.stderr.splitlines() == deprecated


def test_info_markdown_card(good_dataset: Path, tmp_path: Path) -> None:
    code, out = run("info", str(good_dataset), "--markdown")
    assert code == 0
    for heading in (
        "# good.zarr",
        "## How it was made",
        "## Rig",
        "## Splits",
        "## Labels",
        "## Statistics",
        "## Format",
        "## Loading without rdbev",
    ):
        assert heading in out, heading
    assert (
        "| train | 1 | 20 |" in out
        and "`5.0` m: grid 12 x 16" in out
        and "rdbev-dataset 1.0" in out
    )
    assert "| `logs/drive.mcap` | mcap | 1234 |" in out
    code, _ = run("info", str(good_dataset), "--markdown", "-o", str(tmp_path / "CARD.md"))
    assert code == 0 and (tmp_path / "CARD.md").read_text() == out


def test_info_errors(tmp_path: Path, good_dataset: Path) -> None:
    code, out = run("info", str(tmp_path / "none.zarr"))
    assert code == 1 and out.startswith("error: no dataset at") and "Traceback" not in out
    code, out = run("info", str(good_dataset), "--json", "-", "--markdown")
    assert code == 2 and "--json - and --markdown both print on stdout" in out
    code, out = run("info", "http://127.0.0.1:9/x.zarr", "--storage-option", "novalue")
    assert code == 1 and "error: storage option 'novalue' is not KEY=VALUE" in out
    code, out = run("info", str(good_dataset), "--storage-option", "anon=true")
    assert code == 1 and "apply to URLs only" in out


def test_validate_ok_and_problems(dataset_copy: Callable[[], Path]) -> None:
    path = dataset_copy()
    code, out = run("validate", str(path))
    assert code == 0 and out.startswith(f"valid: {path}")
    code, out = run("validate", str(path), "--json", "-")
    assert code == 0 and json.loads(out) == {"valid": True, "problems": [], "warnings": []}
    flip_byte_in_chunk(path / "sequences/drive-0000/radar/cube/c/0/0/0/0/0/0", 2, 16)
    code, out = run("validate", str(path))
    assert code == 1
    assert f"invalid: {path}: 1 problem(s)" in out
    assert "sequences/drive-0000/radar/cube: frame 2 (chunk 2): crc32c checksum mismatch" in out
    code, out = run("validate", str(path), "--no-data")
    assert code == 0
    code, out = run("validate", str(path), "--json", "-")
    assert code == 1 and json.loads(out)["valid"] is False


def test_help_has_examples() -> None:
    for name in ("info", "validate"):
        code, out = run(name, "--help")
        assert code == 0 and f"Example: rdbev {name}" in out and "--storage-option" in out
