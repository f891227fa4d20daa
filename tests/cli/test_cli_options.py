"""The options every command shares mean the same everywhere, and the old spellings of
renamed options still parse to the new ones with one deprecation line."""

from __future__ import annotations

import importlib
from pathlib import Path

import click
import pytest
from rdbev_cli import _common
from rdbev_cli.main import COMMANDS

from rdbev_data.eval import SPLITS


def _command(name: str) -> click.Command:
    command: click.Command = importlib.import_module(f"rdbev_cli.commands.{name}").command
    return command


def _options(name: str) -> dict[str, click.Option]:
    """Every spelling of every option of the command -> the option."""
    return {
        spelling: param
        for param in _command(name).params
        if isinstance(param, click.Option)
        for spelling in param.opts
    }


def _parse(name: str, args: list[str]) -> dict:
    return _command(name).make_context(name, list(args)).params


def _stderr_lines(capsys: pytest.CaptureFixture) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize("name", list(COMMANDS))
def test_shared_options_mean_the_same_in_every_command(name: str) -> None:
    options = _options(name)
    assert "--out" not in options, "the output option is -o/--output"
    if "--json" in options:
        json_opt = options["--json"]
        assert json_opt.name == "json_path" and json_opt.metavar == "FILE|-"
        assert not json_opt.is_flag and json_opt.callback is _common._check_json_path
    for spelling in ("-o", "--output"):
        if spelling in options:
            assert options[spelling].opts == ["-o", "--output"]
    if "--workers" in options:
        workers = options["--workers"]
        assert workers.type is click.INT and workers.default == 1
        assert (workers.help or "").startswith("Task processes on this machine")
    if "--loader-workers" in options:
        assert options["--loader-workers"].name == "loader_workers"
    if "--split" in options:
        split = options["--split"].type
        assert isinstance(split, click.Choice) and tuple(split.choices) == SPLITS
    if "--device" in options:
        device = options["--device"].type
        assert isinstance(device, click.Choice) and tuple(device.choices) == _common.DEVICES
    if "--res" in options:
        assert options["--res"].type is click.FLOAT


def test_every_command_that_reports_takes_json() -> None:
    # demo writes results.json itself; every other command has --json FILE|-
    assert [name for name in COMMANDS if "--json" not in _options(name)] == ["demo"]


@pytest.mark.parametrize(
    ("name", "old", "new"),
    [
        ("train", ["ds", "--out", "runs/a"], ["ds", "--output", "runs/a"]),
        ("train", ["ds", "--out=runs/a"], ["ds", "-o", "runs/a"]),
        ("train", ["ds", "-o", "r", "--workers", "3"], ["ds", "-o", "r", "--loader-workers", "3"]),
        ("predict", ["run", "ds", "--out", "p.zarr"], ["run", "ds", "--output", "p.zarr"]),
    ],
)
def test_old_spellings_parse_to_the_new_ones(
    name: str, old: list[str], new: list[str], capsys: pytest.CaptureFixture
) -> None:
    expected = _parse(name, new)
    assert _stderr_lines(capsys) == []
    assert _parse(name, old) == expected
    (line,) = _stderr_lines(capsys)
    spelling = next(a for a in old if a.startswith("--")).split("=")[0]
    assert line.startswith(f"warning: {spelling} is deprecated; use --")
    assert line.endswith(f"(removed in {_common.REMOVED_IN})")


def test_train_workers_are_loader_workers_until_removed(capsys: pytest.CaptureFixture) -> None:
    params = _parse("train", ["ds", "-o", "r", "--workers", "2", "--workers", "3"])
    assert params["loader_workers"] == 3 and "workers" not in params
    assert _stderr_lines(capsys) == [
        f"warning: --workers is deprecated; use --loader-workers (removed in {_common.REMOVED_IN})"
    ]
    # after "--" nothing is an option, so nothing is renamed
    assert _common.rename_options(["a", "--", "--out"], {"--out": "--output"}) == [
        "a",
        "--",
        "--out",
    ]


@pytest.mark.parametrize("name", ["inspect", "validate", "info", "export", "view", "viz"])
def test_bare_json_is_stdout_with_one_deprecation_line(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    given = tmp_path / "given.mcap"  # inspect's RAW must exist
    given.write_bytes(b"")
    required = {
        "export": ["-o", "out"],
        "view": ["--sequence", "s", "-o", "a.rrd"],
        "viz": ["--frame", "s:0", "-o", "a.png"],
    }.get(name, [])
    assert _parse(name, [str(given), *required, "--json", "-"])["json_path"] == "-"
    assert _stderr_lines(capsys) == []
    assert _parse(name, [str(given), *required, "--json"])["json_path"] == "-"
    assert _stderr_lines(capsys) == [
        f"warning: --json without a value is deprecated; use --json - "
        f"(removed in {_common.REMOVED_IN})"
    ]


def test_json_file_is_checked_before_any_work(tmp_path: Path) -> None:
    log = tmp_path / "a.pcap"
    log.write_bytes(b"\xd4\xc3\xb2\xa1 not json")
    # the 0.1 flag form before the arguments: a.pcap would be the JSON file
    with pytest.raises(click.BadParameter, match="exists and is not JSON: not overwriting"):
        _parse("inspect", ["--json", str(log), str(log)])
    assert log.read_bytes() == b"\xd4\xc3\xb2\xa1 not json"
    with pytest.raises(click.BadParameter, match="is a folder"):
        _parse("validate", ["--json", str(tmp_path), "ds"])
    with pytest.raises(click.BadParameter, match="does not exist; create it first"):
        _parse("validate", ["ds", "--json", str(tmp_path / "no" / "r.json")])
    earlier = tmp_path / "r.json"
    earlier.write_text('{"valid": true}\n')
    assert _parse("validate", ["ds", "--json", str(earlier)])["json_path"] == str(earlier)
