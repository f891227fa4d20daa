"""Fixtures of the label tests: a small dataset with synthetic LiDAR scenes."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from support.labels import write_labels_dataset


@pytest.fixture(scope="session")
def labels_dataset_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_labels_dataset(tmp_path_factory.mktemp("labels-ds") / "drive.zarr")


@pytest.fixture
def labels_dataset(labels_dataset_template: Path, tmp_path: Path) -> Callable[[str], Path]:
    """Makes a fresh copy of the dataset (no labels yet) under ``tmp_path / name``."""

    def make(name: str = "drive.zarr") -> Path:
        target = tmp_path / name
        shutil.copytree(labels_dataset_template, target)
        return target

    return make
