"""Fixtures of the executor tests: real Dask clusters (see support/dask_cluster.py), torn
down after the test even when it fails."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from support.dask_cluster import DaskCluster, start_cluster, stop_cluster


@contextmanager
def _running(folder: Path, **options: int) -> Iterator[DaskCluster]:
    cluster = start_cluster(folder, **options)
    try:
        yield cluster
    finally:
        stop_cluster(cluster)


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DaskCluster]:
    """A cluster shared by the tests of a module (do not kill its workers)."""
    with _running(tmp_path_factory.mktemp("dask")) as cluster:
        yield cluster


@pytest.fixture
def fresh_dask_cluster(tmp_path: Path) -> Iterator[DaskCluster]:
    """A cluster of its own, for a test that kills workers."""
    with _running(tmp_path / "dask") as cluster:
        yield cluster


@pytest.fixture
def fragile_dask_cluster(tmp_path: Path) -> Iterator[DaskCluster]:
    """A cluster of its own whose scheduler gives up on a task at its first worker death
    (KilledWorker at once, as after Dask's retries)."""
    with _running(tmp_path / "dask", allowed_failures=0) as cluster:
        yield cluster
