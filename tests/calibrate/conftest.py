"""Small simulated datasets for the calibration tests, made once per session.

``rig_error_dataset``: one 6 s urban drive (cruising at 10 m/s, then braking to a stop) logged with the
radar 2 deg and 0.3 m off the rig file and stamped 60 ms late, ingested with the
nominal rig, labelled at 0.5 m; ``clean_dataset``: the same drive with the rig as the
file says; ``mirrored_dataset``: 3 s of another drive with the rx channels sent in the
reverse order.  ``standing_dataset``: 2 s of an ego that never moves.
``short_dataset``: 0.6 s (6 frames); ``unlabelled_dataset``: the same without labels.
``two_drives_dataset``: two 1.2 s drives with a light LiDAR scan (for ``--workers``).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from rdbev_data.config import load_rig
from rdbev_data.ingest import IngestOptions, ingest
from rdbev_data.labels import build_labels
from rdbev_data.sim import LidarSimOptions, MountError, SceneOptions, SimOptions, simulate


def _dataset(
    root: Path, name: str, seconds: float, seed: int, options: SimOptions, sequences: int = 1
) -> Path:
    logs = root / f"{name}-logs"
    simulate(logs, sequences=sequences, seconds=seconds, seed=seed, options=options)
    return _ingest(logs, root / f"{name}.zarr", labels=True)


@pytest.fixture(scope="session")
def rig_error_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    options = SimOptions(mount_error=MountError(yaw_deg=2.0, y_m=0.3), clock_offset_s=0.06)
    return _dataset(tmp_path_factory.mktemp("calib"), "wrong", 6.0, 4, options)  # 10 m/s to a stop


@pytest.fixture(scope="session")
def clean_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _dataset(tmp_path_factory.mktemp("calib"), "clean", 6.0, 4, SimOptions())


@pytest.fixture(scope="session")
def mirrored_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    options = SimOptions(mirror_rx=True)
    return _dataset(tmp_path_factory.mktemp("calib"), "mirrored", 3.0, 5, options)


@pytest.fixture(scope="session")
def standing_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    scene = SceneOptions(ego_motion="constant", ego_speed_mps=(0.0, 0.0))
    return _dataset(tmp_path_factory.mktemp("calib"), "standing", 2.0, 2, SimOptions(scene=scene))


@pytest.fixture(scope="session")
def two_drives_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    options = SimOptions(lidar=LidarSimOptions(azimuth_decimation=3))
    return _dataset(tmp_path_factory.mktemp("calib"), "two", 1.2, 4, options, sequences=2)


@pytest.fixture(scope="session")
def short_logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    logs = tmp_path_factory.mktemp("calib") / "short-logs"
    simulate(logs, sequences=1, seconds=0.6, seed=3)
    return logs


def _ingest(logs: Path, out: Path, labels: bool) -> Path:
    ingest(sorted(logs.glob("*.mcap")), out, IngestOptions(rig=load_rig(logs / "rig.toml")))
    if labels:
        build_labels(out, 0.5)
    return out


@pytest.fixture(scope="session")
def short_dataset(short_logs: Path) -> Path:
    return _ingest(short_logs, short_logs.parent / "short.zarr", labels=True)


@pytest.fixture(scope="session")
def unlabelled_dataset(short_logs: Path) -> Path:
    return _ingest(short_logs, short_logs.parent / "unlabelled.zarr", labels=False)
