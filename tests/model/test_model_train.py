"""Training: overfitting, checkpoints, resume, prediction round trip, errors."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from support.model import make_dataset, small_rig  # noqa: E402

from rdbev_data.config import GridSpec, RadarConfig, RigConfig  # noqa: E402
from rdbev_data.errors import LabelError, ModelError  # noqa: E402
from rdbev_data.eval import open_predictions  # noqa: E402
from rdbev_data.model import (  # noqa: E402
    RdBevFrames,
    build_model,
    file_sha256,
    load_checkpoint,
    masked_focal_loss,
    model_config,
    predict,
    resolve_amp,
    resolve_device,
    save_checkpoint,
    train,
)
from rdbev_data.model import _train as train_module  # noqa: E402

# Training is checked on a coarse grid (30 x 38 cells): the steps cost a quarter of those
# at 0.5 m, and what these tests check does not depend on the cell size (the shapes per
# resolution are test_model_network's).
RES = 2.0
FAST = {"preset": "tiny", "lr": 3e-3, "device": "cpu", "progress": False, "res_m": RES}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("data") / "ds.zarr", resolutions=(RES,))


def test_tiny_model_overfits_a_few_frames() -> None:
    torch.manual_seed(0)
    cfg = replace(
        model_config("tiny", radar=RadarConfig(n_range=32, n_doppler=16)), grid=GridSpec(res_m=2.0)
    )
    model = build_model(cfg)
    g = torch.Generator().manual_seed(1)
    x = torch.randn(4, 2, 16, 32, 16, generator=g)
    height, width = cfg.grid.shape
    rows, cols = torch.meshgrid(torch.arange(height), torch.arange(width), indexing="ij")
    targets = []
    for k in range(4):  # a point target per frame: phase ramp over rx <-> a BEV blob
        r_bin, az = 4 + 6 * k, -0.4 + 0.25 * k
        phase = torch.arange(8) * math.pi * math.sin(az)
        x[k, :, :8, r_bin, 3] += 30 * torch.cos(phase)
        x[k, :, 8:, r_bin, 3] += 30 * torch.sin(phase)
        cy, cx = 0.9 * r_bin * math.cos(az), width / 2 + 0.9 * r_bin * math.sin(az)
        targets.append((((rows - cy) ** 2 + (cols - cx) ** 2) < 6).float())
    target = torch.stack(targets)
    sup = torch.ones_like(target, dtype=torch.bool)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(50):
        loss = masked_focal_loss(model(x), target, sup)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert min(losses[-10:]) < losses[0] / 3, losses[::5]


def _interrupt_after_first_epoch(monkeypatch: pytest.MonkeyPatch) -> None:
    real = train_module._write_json

    def write_then_stop(path: Path, data: dict) -> None:
        real(path, data)
        raise KeyboardInterrupt

    monkeypatch.setattr(train_module, "_write_json", write_then_stop)


@pytest.mark.parametrize("augment", ["none", "mirror"])
def test_train_save_resume_equals_uninterrupted(
    dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, augment: str
) -> None:
    straight = train(dataset, tmp_path / "straight", epochs=2, seed=3, augment=augment, **FAST)
    assert straight.epochs_done == 2 and straight.start_epoch == 0
    history = json.loads((tmp_path / "straight" / "history.json").read_text())
    assert [h["epoch"] for h in history["epochs"]] == [1, 2]
    assert all(h["val_ap"] is not None and h["train_loss"] > 0 for h in history["epochs"])
    assert history["dataset_id"] == straight_ckpt_id(tmp_path / "straight")

    with monkeypatch.context() as m:
        _interrupt_after_first_epoch(m)
        with pytest.raises(KeyboardInterrupt):
            train(dataset, tmp_path / "resumed", epochs=2, seed=3, augment=augment, **FAST)
    assert load_checkpoint(tmp_path / "resumed").epoch == 1
    assert load_checkpoint(tmp_path / "resumed").train_config.augment == augment
    resumed = train(dataset, tmp_path / "resumed", resume=True, **FAST)
    assert resumed.start_epoch == 1 and [h["epoch"] for h in resumed.history] == [1, 2]
    a = load_checkpoint(tmp_path / "straight").data
    b = load_checkpoint(tmp_path / "resumed").data
    assert a["epoch"] == b["epoch"] == 2 and a["global_step"] == b["global_step"] == 6
    for name, tensor in a["model_state"].items():
        assert torch.equal(tensor, b["model_state"][name]), name
    assert a["history"][1]["val_ap"] == b["history"][1]["val_ap"]
    # a finished run resumes to a no-op
    again = train(dataset, tmp_path / "resumed", resume=True, **FAST)
    assert again.start_epoch == 2 and again.epochs_done == 2


def test_mirror_changes_training_and_is_refused_on_an_offset_rig(
    dataset: Path, tmp_path: Path
) -> None:
    plain = train(dataset, tmp_path / "plain", epochs=1, seed=1, **FAST)
    mirrored = train(dataset, tmp_path / "mirror", epochs=1, seed=1, augment="mirror", **FAST)
    assert plain.history[0]["train_loss"] != mirrored.history[0]["train_loss"]
    rig = small_rig()
    offset = replace(rig, radar=replace(rig.radar, y_m=0.8))
    other = make_dataset(tmp_path / "offset.zarr", rig=offset, resolutions=(RES,))
    with pytest.raises(ModelError, match="off the centre line.*--augment none"):
        train(other, tmp_path / "refused", epochs=1, augment="mirror", **FAST)
    assert not (tmp_path / "refused" / "checkpoint.pt").exists()


def straight_ckpt_id(run: Path) -> str:
    return load_checkpoint(run).dataset_id


def test_checkpoint_contents_load_weights_only(dataset: Path, tmp_path: Path) -> None:
    train(
        dataset,
        tmp_path / "run",
        epochs=1,
        chirps="B",
        rd_ablation="doppler",
        input_norm="frame",
        **FAST,
    )
    raw = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert raw["format"] == "rdbev-checkpoint" and raw["version"] == 1
    assert raw["res"] == "2.0" and raw["epoch"] == 1
    assert raw["dataset"]["dataset_id"] == RdBevFrames(dataset, "train", RES).dataset_id
    assert raw["model_config"]["chirps"] == "B" and raw["model_config"]["rd_ablation"] == "doppler"
    assert raw["model_config"]["input_norm"] == "frame"
    assert raw["model_config"]["n_range"] == 32 and raw["train_config"]["lr"] == 3e-3
    assert {"optimizer_state", "scheduler_state", "scaler_state", "history"} <= set(raw)
    ckpt = load_checkpoint(tmp_path / "run")
    assert ckpt.model_config.chirps == "B" and ckpt.train_config.epochs == 1


def test_predict_round_trip(dataset: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    train(dataset, run, epochs=1, **FAST)
    out = predict(
        run, dataset, "val", out=tmp_path / "preds.zarr", device="cpu", batch_size=3, progress=False
    )
    preds = open_predictions(out)
    assert preds.sequence_ids() == ["seq-c"]
    assert preds.producer["kind"] == "model"
    assert preds.producer["checkpoint_sha256"] == file_sha256(run / "checkpoint.pt")
    assert preds.producer["config"]["model"]["preset"] == "tiny"
    assert preds.dataset_id == RdBevFrames(dataset, "val", RES).dataset_id
    probs = np.asarray(preds.probs("seq-c"))
    assert probs.dtype == np.float16 and probs.shape == (4, 30, 38)
    ckpt = load_checkpoint(run)
    model = build_model(ckpt.model_config).eval()
    model.load_state_dict(ckpt.data["model_state"])
    frames = RdBevFrames(dataset, "val", RES)
    with torch.no_grad():
        expected = torch.sigmoid(model(torch.stack([frames[i]["rd"] for i in range(4)])))
    assert np.allclose(probs.astype(np.float32), expected.numpy(), atol=1e-3)
    with pytest.raises(Exception, match="exists|overwrite"):
        predict(run, dataset, "val", out=out, device="cpu", progress=False)
    predict(run, dataset, None, out=out, device="cpu", overwrite=True, progress=False)
    assert open_predictions(out).sequence_ids() == ["seq-a", "seq-b", "seq-c"]


def test_val_split_may_be_empty(tmp_path: Path) -> None:
    ds = make_dataset(
        tmp_path / "train-only.zarr", sequences={"s1": ("train", 3)}, resolutions=(RES,)
    )
    result = train(ds, tmp_path / "run", epochs=1, **FAST)
    assert result.history[0]["val_ap"] is None and result.history[0]["val_loss"] is None


def test_train_errors(dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(LabelError, match="no labels at resolution '0.4'"):
        train(dataset, tmp_path / "r1", epochs=1, **{**FAST, "res_m": 0.4})
    val_only = make_dataset(
        tmp_path / "val-only.zarr", sequences={"v": ("val", 2)}, resolutions=(RES,)
    )
    with pytest.raises(ModelError, match="split 'train' has no frames"):
        train(val_only, tmp_path / "r2", epochs=1, **FAST)
    with pytest.raises(ModelError, match="loader_workers = -1 must be >= 0"):
        train(dataset, tmp_path / "r3", loader_workers=-1, **FAST)
    with pytest.raises(ModelError, match="epochs = 0"):
        train(dataset, tmp_path / "r3", epochs=0, **FAST)
    with pytest.raises(ModelError, match="no checkpoint here"):
        train(dataset, tmp_path / "r4", resume=True, **FAST)
    train(dataset, tmp_path / "r5", epochs=1, **FAST)
    with pytest.raises(ModelError, match="already exists; pass --resume"):
        train(dataset, tmp_path / "r5", epochs=1, **FAST)
    with pytest.raises(ModelError, match="these differ: epochs 3 \\(run has 1\\)"):
        train(dataset, tmp_path / "r5", epochs=3, resume=True, **FAST)
    other = make_dataset(tmp_path / "other.zarr", resolutions=(RES,))
    with pytest.raises(ModelError, match="was trained on dataset"):
        train(other, tmp_path / "r5", resume=True, **FAST)


def test_train_workers_is_the_old_name_of_loader_workers(
    dataset: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    counts: list[int] = []

    def loader(dataset: RdBevFrames, batch_size: int, loader_workers: int, *rest: object) -> None:
        counts.append(loader_workers)
        raise ModelError("stop before training")

    monkeypatch.setattr(train_module, "_loader", loader)
    with pytest.raises(ModelError, match="stop before training"):
        train(dataset, tmp_path / "new", loader_workers=2, epochs=1, **FAST)
    with (
        pytest.warns(
            DeprecationWarning, match=r"train\(workers=\.\.\.\) is deprecated.*use loader_workers="
        ),
        pytest.raises(ModelError, match="stop before training"),
    ):
        train(dataset, tmp_path / "old", workers=2, epochs=1, **FAST)
    assert counts == [2, 2]
    with (
        pytest.warns(DeprecationWarning),
        pytest.raises(ModelError, match="loader_workers = -1 must be >= 0"),
    ):
        train(dataset, tmp_path / "old", workers=-1, **FAST)
    with pytest.raises(
        ModelError, match="old name of loader_workers = 1; give loader_workers only"
    ):
        train(dataset, tmp_path / "both", workers=2, loader_workers=1, **FAST)


def test_bad_checkpoints(dataset: Path, tmp_path: Path) -> None:
    garbage = tmp_path / "garbage" / "checkpoint.pt"
    garbage.parent.mkdir()
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(ModelError, match="not a readable rdbev checkpoint"):
        load_checkpoint(garbage.parent)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(2)}, foreign)
    with pytest.raises(ModelError, match="not an rdbev checkpoint"):
        load_checkpoint(foreign)
    future = tmp_path / "future.pt"
    save_checkpoint(future, {"x": 1})
    data = torch.load(future, weights_only=True)
    torch.save({**data, "version": 99}, future)
    with pytest.raises(ModelError, match="version 99 is not supported"):
        load_checkpoint(future)
    partial = tmp_path / "partial.pt"
    save_checkpoint(partial, {"epoch": 1})
    with pytest.raises(ModelError, match="lacks"):
        load_checkpoint(partial)
    with pytest.raises(ModelError, match="no checkpoint here"):
        predict(tmp_path / "nothing", dataset, out=tmp_path / "p.zarr", device="cpu")


def test_predict_rejects_other_cube_shapes(dataset: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    train(dataset, run, epochs=1, **FAST)
    wide = make_dataset(tmp_path / "wide.zarr", rig=small_rig(n_range=40))
    with pytest.raises(ModelError, match="was trained on \\(2, 8, 32, 16, 2\\)"):
        predict(run, wide, out=tmp_path / "p.zarr", device="cpu", progress=False)
    with pytest.raises(ModelError, match="split 'test' has no frames"):
        predict(run, dataset, "test", out=tmp_path / "p.zarr", device="cpu", progress=False)


def test_device_and_amp_resolution() -> None:
    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ModelError, match="device 'tpu'"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ModelError, match="CUDA is not available"):
            resolve_device("cuda")
    cpu = torch.device("cpu")
    assert resolve_amp("auto", cpu) is None and resolve_amp("none", cpu) is None
    with pytest.raises(ModelError, match="CUDA only"):
        resolve_amp("bf16", cpu)


def test_four_chirp_twelve_rx_rig_trains_on_a_chirp_subset(tmp_path: Path) -> None:
    # A DRVEGRD 169-like rig (4 chirps, 12 rx): the model takes any subset of its chirps.
    base = small_rig(n_range=24).radar
    lam = base.wavelength_m
    radar = replace(
        base,
        chirp_labels=("A", "B", "C", "D"),
        chirp_tx=((0,), (1,), (2,), (0, 1, 2)),
        tx_positions_m=(0.0, 0.01, 0.02),
        n_rx=12,
        rx_positions_m=tuple(i * lam / 2 for i in range(12)),
    )
    ds = make_dataset(tmp_path / "169.zarr", rig=RigConfig(radar=radar), resolutions=(RES,))
    result = train(ds, tmp_path / "run", epochs=1, chirps="A,B,D", **FAST)
    assert result.history[0]["val_ap"] is not None
    ckpt = load_checkpoint(tmp_path / "run")
    assert ckpt.model_config.chirp_indices == (0, 1, 3) and ckpt.model_config.n_rx == 12
    preds = predict(tmp_path / "run", ds, out=tmp_path / "p.zarr", device="cpu", progress=False)
    stored = open_predictions(preds)
    assert stored.complete and stored.sequence_ids()
    with pytest.raises(
        ModelError, match="unknown label\\(s\\) 'E'; pick from the rig's chirp labels A, B, C, D"
    ):
        train(ds, tmp_path / "run2", epochs=1, chirps="A,E", **FAST)
