"""Fixtures of the export tests (helpers live in support/export.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from support.export import write_dataset


@pytest.fixture(scope="session")
def source_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three sequences (a: 21 train, b: 4 val, c: 3 train), labels at 5.0 m everywhere
    and at 4.0 m in a and b.  Read-only."""
    return write_dataset(tmp_path_factory.mktemp("source") / "src.zarr")
