"""`rdbev demo` end to end on a very small simulation, and its reuse of finished steps."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli

pytest.importorskip("torch")
pytest.importorskip("matplotlib")


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_demo_runs_and_reuses(tmp_path) -> None:
    out = tmp_path / "demo"
    args = ["demo", str(out), "--sequences", "2", "--seconds", "1.5", "--epochs", "1"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert "| Random prior |" in result.output and "Range-energy projection" in result.output
    assert "beyond the paper" in result.output
    results = json.loads((out / "results.json").read_text())
    methods = [r["method"] for r in results["results"]]
    assert len(methods) == 5 and methods[-1].startswith("RD-BEV")
    if results["model_beats_baselines"]:
        assert "above every baseline" in result.output and results["below"] == []
    else:
        assert "NOT above these baselines" in result.output
        assert results["below"] and all(m in result.output for m in results["below"])
    aps = [r["ap"] for r in results["results"]]
    baselines = zip(methods[:-1], aps[:-1], strict=True)
    assert results["below"] == [m for m, ap in baselines if ap >= aps[-1]]
    assert all(results["steps"][s] == "done" for s in ("simulate", "ingest", "labels", "train"))
    for fig in results["figures"]:
        assert Path(fig).is_file(), fig
    assert (out / "figures" / "qualitative.png").stat().st_size > 10_000
    again = CliRunner().invoke(cli, args)
    assert again.exit_code == 0, again.output
    steps = json.loads((out / "results.json").read_text())["steps"]
    assert set(steps.values()) == {"reused"}
    # other training settings (another --epochs, or a run of an older version) train
    # and predict again instead of failing on the old checkpoint
    more = CliRunner().invoke(cli, [*args[:-1], "2"])
    assert more.exit_code == 0, more.output
    assert "trained with other settings; training again" in more.output
    steps = json.loads((out / "results.json").read_text())["steps"]
    assert steps["train"] == steps["predict"] == "done" and steps["simulate"] == "reused"
    history = json.loads((out / "runs" / "tiny" / "history.json").read_text())
    assert len(history["epochs"]) == 2
