"""Fixtures of the store tests (helpers live in support/store.py)."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from support.store import small_rig_config, write_dataset

from rdbev_data.config import RigConfig


@pytest.fixture(scope="session")
def small_rig() -> RigConfig:
    return small_rig_config()


@pytest.fixture(scope="session")
def good_dataset(tmp_path_factory: pytest.TempPathFactory, small_rig: RigConfig) -> Path:
    """A valid dataset with two sequences (20 and 5 frames) and labels at 5.0 m.
    Read-only: tests that change it use ``dataset_copy``."""
    return write_dataset(tmp_path_factory.mktemp("good") / "good.zarr", small_rig)


@pytest.fixture
def dataset_copy(good_dataset: Path, tmp_path: Path) -> Callable[[], Path]:
    def make() -> Path:
        target = tmp_path / "copy.zarr"
        shutil.copytree(good_dataset, target)
        return target

    return make
