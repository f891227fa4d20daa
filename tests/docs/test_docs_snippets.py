"""The Python snippets of README.md and docs/FORMAT.md run as written, without pandas,
on a small dataset of the reference shapes; their shape comments hold."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from support.datasets import Frame, write_dataset

from rdbev_data.config import GridSpec, default_rig

REPO = Path(__file__).resolve().parents[2]
DOCS = ("README.md", "docs/FORMAT.md")
# pandas is no dependency of rdbev: the snippets must not need it even where it is
# installed, so the child process finds no pandas (as after the README's install)
NO_PANDAS = """\
import sys
class _NoPandas:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "pandas":
            raise ModuleNotFoundError("No module named 'pandas'", name="pandas")
sys.meta_path.insert(0, _NoPandas())
"""
# `name = ...  # (2, 8, 200, 128, 2) int16`: the value's shape and dtype, checked
_SHAPE_COMMENT = re.compile(r"^(\w+) = .*#\s*(\([0-9, ]+\))\s+(\w+)\s*$")


def python_snippets(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```$", text, flags=re.MULTILINE | re.DOTALL)


def shape_checks(snippet: str) -> str:
    checks = []
    for line in snippet.splitlines():
        m = _SHAPE_COMMENT.match(line)
        if m:
            name, shape, dtype = m.groups()
            checks.append(
                f"assert ({name}.shape, str({name}.dtype)) == ({shape}, {dtype!r}), "
                f"({name}.shape, {name}.dtype)"
            )
    return "\n".join(checks)


@pytest.fixture(scope="module")
def drives(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``drives.zarr`` as the snippets name it: the reference rig (cubes (2, 8, 200,
    128, 2)), two sequences of 2 frames, labels at 0.5 m (120 x 152)."""
    folder = tmp_path_factory.mktemp("snippets")
    path = folder / "drives.zarr"
    rig = default_rig()
    grid = GridSpec(res_m=0.5)
    rng = np.random.default_rng(0)
    shape = (len(rig.radar.chirp_labels), rig.radar.n_rx, rig.radar.n_range, rig.radar.n_doppler)

    def frame_of(s: int, _: str, i: int) -> Frame:
        t = 10**9 * (10 * s + 1) + i * 55_555_555
        cube = rng.integers(-99, 99, (*shape, 2)).astype(np.int16)
        points = rng.normal(size=(5, 4)).astype(np.float32)
        return Frame(cube, t, points, t, sensor_time=i, frame_counter=i)

    write_dataset(
        path,
        rig,
        {"drive-0000": ("train", 2), "drive-0001": ("val", 2)},
        frame_of,
        labels={grid: lambda *_: rng.integers(0, 4, grid.shape).astype(np.uint8)},
        sources=[{"path": "drive.mcap", "format": "mcap", "size_bytes": 1, "sha256": "0" * 64}],
    )
    return folder


@pytest.mark.parametrize("doc", DOCS)
def test_python_snippets_run_as_written(doc: str, drives: Path) -> None:
    snippets = python_snippets((REPO / doc).read_text("utf-8"))
    assert snippets, f"{doc} has no python snippet"
    for snippet in snippets:
        code = NO_PANDAS + snippet + "\n" + shape_checks(snippet)
        result = subprocess.run(
            [sys.executable, "-c", code], cwd=drives, capture_output=True, text=True, timeout=300
        )
        assert result.returncode == 0, f"{doc}:\n{snippet}\n{result.stderr}"


def test_shape_comments_are_checked() -> None:
    checks = shape_checks(
        textwrap.dedent(
            """\
            cube = seq["radar/cube"][0]   # (2, 8, 200, 128, 2) int16
            x = 1
            """
        )
    )
    assert checks.startswith(
        "assert (cube.shape, str(cube.dtype)) == ((2, 8, 200, 128, 2), 'int16')"
    )
