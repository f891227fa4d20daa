"""`rdbev train` / `rdbev predict`: success, one-line errors, torch missing, examples."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from click.testing import CliRunner  # noqa: E402
from rdbev_cli.main import cli  # noqa: E402
from support.cli import one_error_line  # noqa: E402
from support.model import make_dataset  # noqa: E402

from rdbev_data.eval import open_predictions  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
FAST = ["--preset", "tiny", "--epochs", "1", "--device", "cpu", "--no-progress"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # 0.5 m for the examples; 2 m (30 x 38 cells) for the commands, whose training steps
    # cost a quarter of those at 0.5 m
    return make_dataset(tmp_path_factory.mktemp("data") / "ds.zarr", resolutions=(0.5, 2.0))


def test_train_and_predict(dataset: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    run = tmp_path / "run"
    result = runner.invoke(
        cli,
        [
            *("train", str(dataset), "--res", "2", "--loader-workers", "1", *FAST),
            *("--json", "-", "-o", str(run)),
        ],
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["epochs_done"] == 1 and summary["device"] == "cpu"
    assert summary["history"][0]["epoch"] == 1
    assert (run / "checkpoint.pt").is_file() and (run / "history.json").is_file()
    preds = tmp_path / "preds.zarr"
    result = runner.invoke(
        cli,
        [
            *("predict", str(run), str(dataset), "-o", str(preds), "--device", "cpu"),
            *("--no-progress", "--json", "-"),
        ],
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["path"] == str(preds) and summary["split"] == "val" and summary["res"] == "2.0"
    assert summary["sequences"] == 1 and summary["frames"] == 4  # seq-c, the val split
    assert open_predictions(preds).grid.shape == (30, 38)
    # the spellings of 0.1 (--out, and --workers for DataLoader processes) still work,
    # each with one deprecation line
    result = runner.invoke(
        cli,
        ["train", str(dataset), "--resume", "--no-progress", "--workers", "0", "--out", str(run)],
    )
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("1 epochs")
    assert result.stderr.splitlines() == [
        "warning: --workers is deprecated; use --loader-workers (removed in 0.3)",
        "warning: --out is deprecated; use --output (removed in 0.3)",
    ]


def test_one_line_errors(dataset: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    line = one_error_line(
        runner.invoke(
            cli, ["train", str(dataset), "--res", "0.35", *FAST, "-o", str(tmp_path / "r")]
        )
    )
    assert "no labels at resolution '0.35'" in line
    line = one_error_line(
        runner.invoke(
            cli, ["train", str(tmp_path / "missing.zarr"), *FAST, "-o", str(tmp_path / "r")]
        )
    )
    assert "missing.zarr" in line
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "checkpoint.pt").write_bytes(b"\x00" * 10)
    line = one_error_line(
        runner.invoke(
            cli,
            ["predict", str(bad), str(dataset), "-o", str(tmp_path / "p.zarr"), "--device", "cpu"],
        )
    )
    assert "not a readable rdbev checkpoint" in line
    run = tmp_path / "run"
    train_args = ["train", str(dataset), "--res", "2", *FAST, "-o", str(run)]
    assert runner.invoke(cli, train_args).exit_code == 0
    line = one_error_line(
        runner.invoke(
            cli,
            [
                "predict",
                str(run),
                str(dataset),
                "--split",
                "train",
                "-o",
                str(tmp_path / "p.zarr"),
                "--device",
                "cpu",
                "--amp",
                "fp16",
            ],
        )
    )
    assert "CUDA" in line
    line = one_error_line(
        runner.invoke(cli, ["train", str(dataset), "--resume", "--lr", "0.5", "-o", str(run)])
    )
    assert "these differ: lr 0.5" in line


@pytest.mark.parametrize("name", ["train", "predict"])
def test_help_has_examples(name: str) -> None:
    result = CliRunner().invoke(cli, [name, "--help"])
    assert (
        result.exit_code == 0 and "Examples:" in result.output and f"rdbev {name}" in result.output
    )


def test_without_torch_one_line_error(dataset: Path, tmp_path: Path) -> None:
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "from click.testing import CliRunner\n"
        "from rdbev_cli.main import cli\n"
        "r = CliRunner()\n"
        "h = r.invoke(cli, ['train', '--help'])\n"
        "assert h.exit_code == 0, h.output\n"
        f"a = r.invoke(cli, ['train', {str(dataset)!r}, '-o', {str(tmp_path / 'r')!r}])\n"
        f"b = r.invoke(cli, ['predict', 'run', {str(dataset)!r}, '-o', 'p.zarr'])\n"
        "print(a.exit_code, a.stderr.strip()); print(b.exit_code, b.stderr.strip())\n"
        "import rdbev_data.model as m; print(m.ModelConfig().preset)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    message = "error: the model needs the torch extra: pip install 'rdbev-data[torch]'"
    assert out.stdout.splitlines() == [f"1 {message}", f"1 {message}", "tiny"]


def _load_example(name: str):  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(name, REPO / "examples" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_train_baseline_example(
    dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    example = _load_example("train_baseline")
    fast = ["--epochs", "1", "--preset", "tiny", "--device", "cpu"]
    assert example.main([str(dataset), *fast, "--out", str(tmp_path / "run")]) == 0
    out = capsys.readouterr().out
    assert (
        "trained 1 epochs" in out and "AP" in out and "RD-BEV tiny, polar lift, chirps AB (" in out
    )
    assert example.main([str(dataset), "--res", "0.35", *fast, "--out", str(tmp_path / "r2")]) == 1
    assert "no labels at resolution '0.35'" in capsys.readouterr().err


@pytest.mark.slow
def test_paper_tables_example(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    ds = make_dataset(
        tmp_path / "ds.zarr",
        resolutions=(0.5, 0.4, 0.35),
        sequences={"t1": ("train", 4), "v1": ("val", 2)},
    )
    example = _load_example("paper_tables")
    args = [
        str(ds),
        "--out",
        str(tmp_path / "paper"),
        "--preset",
        "tiny",
        "--epochs",
        "1",
        "--device",
        "cpu",
        "--input-norm",
        "log",
        "--augment",
        "mirror",
        "--quiet",
    ]
    assert example.main(args) == 0
    out = capsys.readouterr().out
    for text in (
        "Chirp configuration",
        "A-only",
        "B-only",
        "A+B",
        "Doppler-collapsed",
        "Range-collapsed",
        "0.35 m",
        "UHR",
    ):
        assert text in out
    tables = json.loads((tmp_path / "paper" / "tables.json").read_text())
    assert len(tables["runs"]) == 7
    assert tables["settings"]["augment"] == "mirror" and tables["settings"]["input_norm"] == "log"
    mtimes = {
        p: p.stat().st_mtime_ns for p in (tmp_path / "paper" / "runs").glob("*/checkpoint.pt")
    }
    assert example.main(args) == 0  # finished runs are reused, not retrained
    assert mtimes == {p: p.stat().st_mtime_ns for p in mtimes}
    more = [a if a != "1" else "2" for a in args]
    assert example.main(more) == 1  # a finished run with other settings is refused
    assert "these differ: epochs 2 (run has 1)" in capsys.readouterr().err
