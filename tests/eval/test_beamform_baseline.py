"""The beamform and cell-prior baselines: stores, reference equality, chirps, errors."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from rdbev_cli.main import cli
from scipy.ndimage import map_coordinates
from support.fakes import FakeDataset, FakeSequence, fake_dataset, synthetic_states

from rdbev_data import beamform as bf
from rdbev_data.config import GridSpec, RadarConfig, RigConfig, default_rig
from rdbev_data.errors import ConfigError, EvalError
from rdbev_data.eval import evaluate, open_predictions, run_baseline
from rdbev_data.eval.bands import cell_polar
from rdbev_data.eval.baselines import parse_chirps, train_cell_prior
from rdbev_data.sim._radar import RadarModel, RadarSimOptions

GRID = GridSpec(res_m=1.0, x_max_m=24.0, y_min_m=-14.0, y_max_m=14.0)


def small_rig(**radar: object) -> RigConfig:
    base = dataclasses.replace(
        default_rig().radar, n_range=80, n_doppler=16, x_m=1.0, y_m=0.5, yaw_deg=3.0
    )
    return dataclasses.replace(default_rig(), radar=dataclasses.replace(base, **radar))


def simulated_cubes(radar: RadarConfig, n_frames: int, seed: int) -> np.ndarray:
    """int16 (n, C, rx, R, D, 2): a few point targets per frame plus noise and leakage."""
    model = RadarModel(radar, RadarSimOptions(noise_rms_counts=2.0))
    rng = np.random.default_rng(seed)
    cubes = []
    for _ in range(n_frames):
        az = rng.uniform(-0.5, 0.5, 3)
        rng_m = rng.uniform(4.0, 22.0, 3)
        pos = np.stack([rng_m * np.cos(az), rng_m * np.sin(az), np.zeros(3)], 1)
        velocity = rng.uniform(-3, 3, 3)
        scat = model.point_scatterers(pos, np.full(3, 5.0), velocity)
        cubes.append(model.synthesize(scat, rng)[0])
    return np.stack(cubes)


def beamform_dataset(rig: RigConfig, n_frames: int = 3) -> FakeDataset:
    rng = np.random.default_rng(7)
    seqs = [
        FakeSequence(
            seq_id,
            split,
            n_frames,
            {GRID.key: synthetic_states(rng, n_frames, GRID)},
            simulated_cubes(rig.radar, n_frames, seed),
            {GRID.key: {"grid": GRID.to_dict()}},
        )
        for seed, (seq_id, split) in enumerate((("t", "train"), ("v", "val")))
    ]
    return FakeDataset(seqs, rig=rig)


def reference_bev(cube: np.ndarray, radar: RadarConfig, chirps: list[int]) -> np.ndarray:
    """The whole baseline in plain numpy/scipy, from the documented formulas."""
    angles = bf.azimuth_grid(radar)
    lam = 299_792_458.0 / radar.carrier_hz
    d = np.asarray(radar.rx_positions_m)
    gain = np.asarray(radar.rx_gain or (1.0,) * radar.n_rx)
    phase = np.radians(np.asarray(radar.rx_phase_deg or (0.0,) * radar.n_rx))
    steer = (gain * np.exp(1j * phase))[None] * np.exp(
        2j * np.pi * np.outer(np.sin(angles), d) / lam
    )
    x = cube[..., 0].astype(np.float64) + 1j * cube[..., 1]
    beams = np.einsum("kn,cnrd->ckrd", steer.conj(), x[chirps])
    power = (np.abs(beams) ** 2).sum(axis=(0, 3)).T  # (R, K)
    cut = math.ceil(1.0 / radar.range_gate_m)
    power[:cut] = power[cut:].min()
    logp = np.log10(power + 1e-6 * power.max())
    norm = (logp - logp.min()) / (logp.max() - logp.min())
    range_m, azimuth_deg = cell_polar(GRID, radar)
    gate = range_m / radar.range_gate_m
    index = (np.radians(azimuth_deg) - angles[0]) / (angles[1] - angles[0])
    inside = (index > -1e-9) & (index < angles.size - 1 + 1e-9) & (gate <= power.shape[0] - 1)
    values = map_coordinates(norm, [gate, np.clip(index, 0, angles.size - 1)], order=1)
    return np.where(inside, values, 0.0)


@pytest.mark.parametrize(("chirps", "index"), [("A", [0]), ("B", [1]), (None, [0, 1])])
def test_beamform_store_equals_plain_reference(
    tmp_path: Path, chirps: str | None, index: list[int]
) -> None:
    rig = small_rig(rx_phase_deg=tuple(4.0 * i for i in range(8)), rx_gain=(1.0,) * 7 + (1.5,))
    ds = beamform_dataset(rig)
    out = run_baseline(ds, GRID.res_m, "beamform", tmp_path / "bf.zarr", chirps=chirps)
    preds = open_predictions(out)
    params = preds.producer["params"]
    assert params["chirps"] == [("A", "B")[i] for i in index] and params["rx_calibration"]
    assert params["n_azimuth"] == 19 and params["leakage_gates"] == 4
    probs = np.asarray(preds.probs("v")[:])
    assert probs.dtype == np.float16 and probs.shape == (3, *GRID.shape)
    for i in range(3):
        expected = reference_bev(ds.sequence("v").cube(i), rig.radar, index)
        np.testing.assert_allclose(probs[i].astype(np.float64), expected, atol=2e-3)
    assert probs.min() == 0.0 and 0.9 < probs.max() <= 1.0  # cells near the strongest target
    result = evaluate(ds, out, GRID.res_m)
    assert result.method == f"Beamform ({'+'.join(params['chirps'])})" and result.frames == 3


def test_beamform_finds_the_targets(tmp_path: Path) -> None:
    """Cells holding a simulated target score above nearly all other cells of the field."""
    rig = small_rig()
    radar = rig.radar
    model = RadarModel(radar, RadarSimOptions(noise_rms_counts=2.0))
    targets = [(10.0, math.radians(-15.0)), (16.0, math.radians(12.0))]
    pos = np.array([[r * math.cos(a), r * math.sin(a), 0.0] for r, a in targets])
    cube, _ = model.synthesize(model.point_scatterers(pos, np.ones(2)), np.random.default_rng(0))
    plan = bf.beamform_plan(GRID, radar, cube.shape, (0, 1))
    bev = bf.beamform_frame(cube, plan)
    field = bev[plan.sampler.inside]
    yaw = math.radians(radar.yaw_deg)
    for r, a in targets:
        x = radar.x_m + r * math.cos(a + yaw)
        y = radar.y_m + r * math.sin(a + yaw)
        row = int((x - GRID.x_min_m) // GRID.res_m)
        col = int((y - GRID.y_min_m) // GRID.res_m)
        assert np.mean(field < bev[row, col]) > 0.97


def test_drvegrd169_like_rig(tmp_path: Path) -> None:
    """4 chirps, 12 rx, 256 x 64: sizes come from the rig and the cube; any label subset."""
    lam = default_rig().radar.wavelength_m
    rig = small_rig(
        chirp_labels=("A", "B", "C", "D"),
        chirp_tx=((0,), (0, 1, 2), (1,), (2,)),
        tx_positions_m=tuple(i * 6 * lam for i in range(3)),
        n_rx=12,
        rx_positions_m=tuple(i * lam / 2 for i in range(12)),
        n_range=256,
        n_doppler=64,
    )
    ds = beamform_dataset(rig, n_frames=2)
    out = run_baseline(ds, GRID.res_m, "beamform", tmp_path / "bf.zarr", chirps="A,C")
    preds = open_predictions(out)
    assert preds.producer["params"]["chirps"] == ["A", "C"]
    assert preds.producer["params"]["n_azimuth"] == math.ceil(math.radians(64) / (1 / 24)) + 1
    expected = reference_bev(ds.sequence("v").cube(1), rig.radar, [0, 2])
    np.testing.assert_allclose(np.asarray(preds.probs("v")[1], np.float64), expected, atol=2e-3)
    assert evaluate(ds, out, GRID.res_m).method == "Beamform (A+C)"


def test_parse_chirps() -> None:
    assert parse_chirps(None, ("A", "B")) == (0, 1)
    assert parse_chirps("AB", ("A", "B")) == (0, 1)
    assert parse_chirps("B", ("A", "B")) == (1,)
    assert parse_chirps("D, A", ("A", "B", "C", "D")) == (0, 3)
    assert parse_chirps("BD", ("A", "B", "C", "D")) == (1, 3)
    assert parse_chirps(["up"], ("up", "down")) == (0,)
    assert parse_chirps("down", ("up", "down")) == (1,)
    with pytest.raises(ConfigError, match=r"chirps 'AC': unknown label\(s\) 'C'; .* labels A, B"):
        parse_chirps("AC", ("A", "B"))
    with pytest.raises(ConfigError, match="given twice"):
        parse_chirps("A,A", ("A", "B"))
    with pytest.raises(ConfigError, match="unknown label"):
        parse_chirps("A,", ("A", "B"))


def test_beamform_refusals(tmp_path: Path) -> None:
    ds = beamform_dataset(small_rig(), n_frames=1)
    with pytest.raises(EvalError, match="apply to the beamform baseline only"):
        run_baseline(ds, GRID.res_m, "range-energy", tmp_path / "x.zarr", chirps="A")
    twelve = dataclasses.replace(ds.rig.radar, n_rx=12, rx_positions_m=(0.0,) * 12)
    bad = dataclasses.replace(ds, rig=dataclasses.replace(ds.rig, radar=twelve))
    with pytest.raises(
        ConfigError, match=r"fake.zarr \(dataset record rig\): radar.rx_positions_m"
    ):
        run_baseline(bad, GRID.res_m, "beamform", tmp_path / "x.zarr")
    assert not (tmp_path / "x.zarr").exists()
    extra = dataclasses.replace(
        ds.rig.radar, chirp_labels=("A", "B", "C"), chirp_tx=((0,), (0,), (0,))
    )
    bad = dataclasses.replace(ds, rig=dataclasses.replace(ds.rig, radar=extra))
    with pytest.raises(ConfigError, match="names 3 chirps but the cubes hold 2"):
        run_baseline(bad, GRID.res_m, "beamform", tmp_path / "x.zarr")


@pytest.fixture
def zero_aperture(monkeypatch: pytest.MonkeyPatch) -> FakeDataset:
    rig = small_rig()
    ds = beamform_dataset(rig, n_frames=1)
    radar = dataclasses.replace(rig.radar, rx_positions_m=(0.0,) * 8)
    ds = dataclasses.replace(ds, rig=dataclasses.replace(rig, radar=radar))
    monkeypatch.setattr("rdbev_data.store.open_dataset", lambda location, storage_options=None: ds)
    return ds


def test_cli_missing_geometry_is_one_error_line(tmp_path: Path, zero_aperture: object) -> None:
    out = tmp_path / "bf.zarr"
    args = ["baselines", "fake.zarr", "--res", "1.0", "--method", "beamform", "-o", str(out)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 1 and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert lines[0].startswith("error: fake.zarr (dataset record rig): radar.rx_positions_m = ")
    assert "spans no aperture" in lines[0] and "[radar] section" in lines[0]
    assert not out.exists()
    result = CliRunner().invoke(cli, [*args, "--chirps", "X"])
    assert result.exit_code == 1 and result.stderr.startswith("error: chirps 'X': unknown label")


def test_cell_prior_equals_hand_count(tmp_path: Path) -> None:
    grid = GridSpec(res_m=2.0, x_max_m=6.0, y_min_m=-2.0, y_max_m=2.0)  # 3 x 2 cells
    states = {
        "t1": np.array([[[3, 2], [1, 0], [2, 2]], [[3, 3], [1, 0], [2, 3]]], np.uint8),
        "t2": np.array([[[2, 1], [1, 0], [3, 3]]], np.uint8),
        "v": np.array([[[2, 3], [3, 0], [2, 2]]], np.uint8),
    }
    split = {"t1": "train", "t2": "train", "v": "val"}
    ds = FakeDataset(
        [
            FakeSequence(
                k, split[k], len(v), {grid.key: v}, None, {grid.key: {"grid": grid.to_dict()}}
            )
            for k, v in states.items()
        ]
    )
    # By hand over the 3 train frames: (0,0) 2 of 3; (0,1) 1 of 2; (1,*) never in M_sup;
    # (2,0) 1 of 3; (2,1) 2 of 3; overall 6 occupied of 11 M_sup cells.
    expected = np.array([[2 / 3, 1 / 2], [6 / 11, 6 / 11], [1 / 3, 2 / 3]])
    counted = train_cell_prior(ds, grid.key, grid)
    np.testing.assert_allclose(counted.prior, expected)
    assert counted.frames == 3 and counted.pos_frac == pytest.approx(6 / 11)
    np.testing.assert_array_equal(counted.support, [[3, 2], [0, 0], [3, 3]])
    out = run_baseline(ds, 2.0, "cell-prior", tmp_path / "cell.zarr", split="all")
    preds = open_predictions(out)
    for seq_id in states:
        probs = np.asarray(preds.probs(seq_id)[:])
        assert probs.dtype == np.float16
        np.testing.assert_array_equal(
            probs, np.broadcast_to(expected.astype(np.float16), probs.shape)
        )
    params = preds.producer["params"]
    assert params["cells_without_support"] == 2 and params["train_cells"] == 11
    assert params["pos_frac_train"] == pytest.approx(6 / 11)
    assert evaluate(ds, out, 2.0, "val").method == "Cell prior"


def test_cell_prior_needs_train_labels(tmp_path: Path, small_grid: GridSpec) -> None:
    rng = np.random.default_rng(3)
    ds = fake_dataset(rng, small_grid, {"v": "val"}, n_frames=2)
    with pytest.raises(EvalError, match="no train sequences; the cell prior"):
        run_baseline(ds, 2.0, "cell-prior", tmp_path / "x.zarr")
    ds = fake_dataset(rng, small_grid, {"t": "train", "v": "val"}, n_frames=2)
    ds.sequence("t").labels_by_res["2.0"][:] = 1
    with pytest.raises(EvalError, match="hold no M_sup cell"):
        run_baseline(ds, 2.0, "cell-prior", tmp_path / "x.zarr")


def test_cli_beamform_then_eval(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ds = beamform_dataset(small_rig(), n_frames=2)
    monkeypatch.setattr("rdbev_data.store.open_dataset", lambda location, storage_options=None: ds)
    out = str(tmp_path / "bf.zarr")
    runner = CliRunner()
    args = ["baselines", "fake.zarr", "--res", "1.0", "--method", "beamform", "-o", out]
    result = runner.invoke(cli, [*args, "--chirps", "AB", "--split", "all"])
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith(f"wrote {out}: beamform at 1.0 m for split all, 2 sequences")
    result = runner.invoke(cli, ["eval", "fake.zarr", out, "--res", "1.0"])
    assert result.exit_code == 0, result.output
    assert "Beamform (A+B)" in result.stdout and "Edges (15-32 deg)" in result.stdout
