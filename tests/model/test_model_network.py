"""Networks: parameter counts, output shapes, normalisation, input ablations, chirps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from rdbev_data.beamform import steering_vectors  # noqa: E402
from rdbev_data.config import RadarConfig  # noqa: E402
from rdbev_data.errors import ModelError  # noqa: E402
from rdbev_data.model import (  # noqa: E402
    LIFTS,
    ModelConfig,
    apply_input_ablation,
    beam_angles_deg,
    build_model,
    count_parameters,
    model_config,
    normalize_rd,
)

GRID_SHAPES = {0.5: (120, 152), 0.4: (150, 190), 0.35: (172, 218)}
SMALL = RadarConfig(n_range=24, n_doppler=16)


@pytest.mark.parametrize(("lift", "pinned"), [("polar", 3_261_673), ("learned", 3_201_985)])
def test_default_parameter_count_is_pinned(lift: str, pinned: int) -> None:
    # The paper's model has about 3.2M trainable parameters.  These numbers change only
    # with a deliberate change of the default widths (then update them and say why).
    n = count_parameters(build_model(model_config("default", lift=lift)))
    assert n == pinned
    assert abs(n - 3.2e6) / 3.2e6 < 0.10
    for res in (0.4, 0.35):  # the learned lift's projection grows with the grid's width
        n = count_parameters(build_model(model_config("default", lift=lift, res_m=res)))
        assert abs(n - 3.2e6) / 3.2e6 < 0.10


@pytest.mark.parametrize("lift", LIFTS)
@pytest.mark.parametrize("res", sorted(GRID_SHAPES))
def test_tiny_preset_is_small(lift: str, res: float) -> None:
    assert count_parameters(build_model(model_config("tiny", lift=lift, res_m=res))) < 450_000


def test_checkpoint_configs_without_a_lift_are_refused() -> None:
    old = model_config("tiny", lift="learned").to_dict()
    del old["lift"]
    with pytest.raises(ModelError, match="no 'lift'.*train the model again"):
        ModelConfig.from_dict(old)


@pytest.mark.parametrize("lift", LIFTS)
@pytest.mark.parametrize("preset", ["default", "tiny"])
@pytest.mark.parametrize("res", sorted(GRID_SHAPES))
def test_output_shape_per_resolution(lift: str, preset: str, res: float) -> None:
    torch.manual_seed(0)
    model = build_model(model_config(preset, lift=lift, res_m=res)).eval()
    x = torch.randn(1, 2, 16, 200, 128) * 300
    with torch.no_grad():
        y = model(x)
    assert tuple(y.shape) == (1, *GRID_SHAPES[res])
    assert torch.isfinite(y).all()


@pytest.mark.parametrize("lift", LIFTS)
def test_model_reads_other_cube_sizes_and_batches(lift: str) -> None:
    radar = RadarConfig(n_range=40, n_doppler=24)
    model = build_model(model_config("tiny", lift=lift, radar=radar)).eval()
    with torch.no_grad():
        y = model(torch.randn(3, 2, 16, 40, 24))
    assert tuple(y.shape) == (3, 120, 152)


def _rig_169() -> RadarConfig:
    """A DRVEGRD 169-like radar: 4 chirps, 12 rx at lambda/2, 256 x 64 cubes."""
    lam = RadarConfig().wavelength_m
    return RadarConfig(
        model="drvegrd-169-like",
        chirp_labels=("A", "B", "C", "D"),
        chirp_tx=((0,), (1,), (2,), (0, 1, 2)),
        tx_positions_m=(0.0, 0.01, 0.02),
        n_rx=12,
        rx_positions_m=tuple(i * lam / 2 for i in range(12)),
        n_range=256,
        n_doppler=64,
    )


@pytest.mark.parametrize("lift", LIFTS)
def test_any_chirp_subset_of_a_four_chirp_rig(lift: str) -> None:
    radar = _rig_169()
    cfg = model_config("tiny", lift=lift, chirps="A,B,D", radar=radar)
    assert cfg.chirp_indices == (0, 1, 3) and cfg.n_chirps == 4 and cfg.n_rx == 12
    model = build_model(cfg).eval()
    x = torch.randn(2, 4, 24, 256, 64) * 50
    changed = x.clone()
    changed[:, 2] = torch.randn_like(changed[:, 2])  # chirp C is not selected
    with torch.no_grad():
        y = model(x)
        assert tuple(y.shape) == (2, 120, 152)
        assert torch.equal(y, model(changed))
        changed[:, 3] *= 3
        assert not torch.equal(y, model(changed))


def test_polar_mixing_starts_as_the_bartlett_beamformer() -> None:
    cfg = model_config("tiny", radar=SMALL)
    model = build_model(cfg).eval()
    radar = cfg.geometry.radar()
    angles = np.deg2rad(beam_angles_deg(cfg))
    a = steering_vectors(radar, angles)  # (K, n)
    # one plane wave from the k-th beam's angle: the beam power peaks at beam k
    k = 9
    wave = a[k]
    x = torch.zeros(1, 2, 16, 24, 16)
    x[0, :, :8, 5, 3] = torch.from_numpy(wave.real.astype(np.float32))
    x[0, :, 8:, 5, 3] = torch.from_numpy(wave.imag.astype(np.float32))
    beams = model.mix(x[:, 0])
    power = beams[0, : cfg.n_azimuth, 5, 3] ** 2 + beams[0, cfg.n_azimuth :, 5, 3] ** 2
    expected = np.abs(a.conj() @ wave / 8) ** 2
    assert np.allclose(power.detach().numpy(), expected, atol=1e-5)
    assert int(power.argmax()) == k
    assert model.mix.weight.requires_grad
    fixed = build_model(dataclasses.replace(cfg, learn_mixing=False))
    assert not fixed.mix.weight.requires_grad


def test_polar_lift_follows_the_radar_pose() -> None:
    # A return straight ahead of the radar lands on the BEV cells straight ahead of the
    # radar's pose: yawing the radar by 20 deg moves the response by 20 deg.
    def response(yaw_deg: float) -> np.ndarray:
        radar = dataclasses.replace(SMALL, yaw_deg=yaw_deg, n_range=200)
        cfg = model_config("tiny", radar=radar)
        model = build_model(cfg).eval()
        feats = torch.zeros(1, 1, cfg.n_range, cfg.n_azimuth)
        centre = int(np.argmin(np.abs(beam_angles_deg(cfg))))
        feats[0, 0, 90, centre] = 1.0  # 90 gates = 29.7 m, boresight
        bev = torch.nn.functional.grid_sample(
            feats, model.lift_grid, mode="bilinear", padding_mode="zeros", align_corners=True
        )
        return bev[0, 0].numpy()

    for yaw in (0.0, 20.0):
        grid = model_config("tiny").grid
        row, col = np.unravel_index(np.argmax(response(yaw)), grid.shape)
        x = grid.x_min_m + (row + 0.5) * grid.res_m - 1.2
        y = grid.y_min_m + (col + 0.5) * grid.res_m
        assert np.hypot(x, y) == pytest.approx(29.7, abs=0.6)
        assert np.degrees(np.arctan2(y, x)) == pytest.approx(yaw, abs=2.0)


def test_normalize_rd_divides_by_rms_over_rx() -> None:
    x = torch.zeros(1, 2, 16, 2, 3)
    x[0, 0, :8, 0, 0] = 3.0  # re of every rx
    x[0, 0, 8:, 0, 0] = 4.0  # im of every rx -> |v| = 5 at every rx
    x[0, 1, 0, 1, 2] = 2.0  # one rx only: mean power 4 / 8 = 0.5
    y = normalize_rd(x, 8)
    assert torch.allclose(y[0, 0, :8, 0, 0], torch.full((8,), 0.6), atol=1e-6)
    assert torch.allclose(y[0, 0, 8:, 0, 0], torch.full((8,), 0.8), atol=1e-6)
    assert y[0, 1, 0, 1, 2].item() == pytest.approx(2.0 / (0.5**0.5), rel=1e-5)
    # cells that are zero stay zero; the scale of the input does not matter
    assert y[0, 0, :, 1, 1].abs().sum() == 0
    assert torch.allclose(normalize_rd(x * 1000, 8), y, atol=1e-5)


def test_normalize_rd_frame_mode_keeps_cell_strengths() -> None:
    g = torch.Generator().manual_seed(2)
    x = torch.randn(2, 2, 16, 6, 5, generator=g)
    x[:, 1] *= 50.0
    y = normalize_rd(x, 8, mode="frame")
    for b in range(2):
        for c in range(2):
            ratio = y[b, c] / x[b, c]  # one divisor per (frame, chirp)
            assert torch.allclose(ratio, ratio.flatten()[0].expand_as(ratio), rtol=1e-5)
            power = (y[b, c, :8] ** 2 + y[b, c, 8:] ** 2).mean()
            assert power.item() == pytest.approx(1.0, rel=1e-4)
    assert torch.allclose(normalize_rd(x * 30, 8, mode="frame"), y, atol=1e-5)
    assert torch.count_nonzero(normalize_rd(torch.zeros(1, 2, 16, 3, 3), 8, mode="frame")) == 0


def test_normalize_rd_log_mode_keeps_phases_and_log_strength() -> None:
    g = torch.Generator().manual_seed(3)
    x = torch.randn(2, 2, 16, 6, 5, generator=g)
    x[0, 0, :, 2, 3] *= 100.0  # one strong cell
    y = normalize_rd(x, 8, mode="log")
    unit = normalize_rd(x, 8, mode="rms")
    # per cell a positive multiple of the paper's form: phases across rx unchanged
    scale = y / unit
    assert torch.allclose(scale, scale[:, :, :1].expand_as(scale), rtol=1e-4)
    power = x[:, :, :8] ** 2 + x[:, :, 8:] ** 2
    rms = power.mean(2, keepdim=True).sqrt()
    expected = torch.log1p(rms / rms.mean(dim=(3, 4), keepdim=True))
    assert torch.allclose(scale[:, :, :1], expected, rtol=1e-4)
    # the strong cell stands out; the overall scale of the input does not matter
    assert scale[0, 0, 0, 2, 3] > 3 * scale[0, 0, 0].median()
    assert torch.allclose(normalize_rd(x * 1000, 8, mode="log"), y, atol=1e-4)
    assert torch.count_nonzero(normalize_rd(torch.zeros(1, 2, 16, 3, 3), 8, mode="log")) == 0


def test_learned_mixing_and_extractor_are_shared_by_both_chirps() -> None:
    model = build_model(model_config("tiny", lift="learned"))
    names = [n for n, _ in model.named_parameters()]
    assert "mix.weight" in names and not any("chirp" in n for n in names)
    assert tuple(model.mix.weight.shape) == (8, 16, 1, 1)  # 1x1 conv, 2 n_rx -> K
    # swapping the chirps swaps the per-chirp feature halves: same weights on both
    x = torch.randn(1, 2, 16, 24, 16)
    feats = []
    for inp in (x, x.flip(1)):
        z = normalize_rd(inp, 8).reshape(2, 16, 24, 16)
        feats.append(model.extractor(model.mix(z)))
    assert torch.allclose(feats[0], feats[1].flip(0), atol=1e-6)


def test_polar_chirps_share_one_mixing_and_doppler_reduction() -> None:
    model = build_model(model_config("tiny", radar=SMALL)).eval()
    x = torch.randn(1, 2, 16, 24, 16) * 20
    with torch.no_grad():
        f = model.polar_features(x)
        g = model.polar_features(x.flip(1))
    per_chirp = f.shape[1] // 2
    assert torch.allclose(f[:, :per_chirp], g[:, per_chirp:], atol=1e-5)
    assert torch.allclose(f[:, per_chirp:], g[:, :per_chirp], atol=1e-5)


def _rand_input() -> torch.Tensor:
    torch.manual_seed(1)
    return torch.randn(2, 2, 16, 6, 5)


@pytest.mark.parametrize("kept", [0, 1])
def test_single_chirp_zeroes_the_other(kept: int) -> None:
    x = _rand_input()
    y = apply_input_ablation(x, (kept,), "none")
    assert torch.equal(y[:, kept], x[:, kept])
    assert torch.count_nonzero(y[:, 1 - kept]) == 0
    assert torch.equal(apply_input_ablation(x, (0, 1), "none"), x)
    assert torch.equal(apply_input_ablation(x, None, "none"), x)


def test_doppler_collapse_is_mean_over_doppler_broadcast() -> None:
    x = _rand_input()
    y = apply_input_ablation(x, None, "doppler")
    assert y.shape == x.shape
    for d in range(x.shape[-1]):
        assert torch.allclose(y[..., d], x.mean(dim=-1), atol=1e-6)
    # range structure is kept: rows differ
    assert not torch.allclose(y[..., 0, :], y[..., 1, :])


def test_range_collapse_is_mean_over_range_broadcast() -> None:
    x = _rand_input()
    y = apply_input_ablation(x, None, "range")
    for r in range(x.shape[-2]):
        assert torch.allclose(y[..., r, :], x.mean(dim=-2), atol=1e-6)
    assert not torch.allclose(y[..., 0], y[..., 1])


def test_ablations_combine_and_leave_input_untouched() -> None:
    x = _rand_input()
    before = x.clone()
    y = apply_input_ablation(x, (1,), "doppler")
    assert torch.equal(x, before)
    assert torch.count_nonzero(y[:, 0]) == 0
    assert torch.allclose(y[:, 1], x[:, 1].mean(-1, keepdim=True).expand_as(x[:, 1]))


@pytest.mark.parametrize("lift", LIFTS)
@pytest.mark.parametrize(("chirps", "absent"), [("A", 1), ("B", 0)])
def test_model_ignores_the_absent_chirp(lift: str, chirps: str, absent: int) -> None:
    torch.manual_seed(0)
    both = build_model(model_config("tiny", lift=lift, radar=SMALL)).eval()
    single = build_model(model_config("tiny", lift=lift, chirps=chirps, radar=SMALL)).eval()
    if lift == "learned":  # the paper's ablation: same architecture, same weights
        single.load_state_dict(both.state_dict())
    x = torch.randn(1, 2, 16, 24, 16) * 50
    changed = x.clone()
    changed[:, absent] = torch.randn_like(changed[:, absent])
    with torch.no_grad():
        assert torch.equal(single(x), single(changed))
        assert not torch.equal(both(x), both(changed))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"chirps": "C"}, "chirps 'C': unknown label"),
        ({"rd_ablation": "angle"}, "rd_ablation = 'angle'"),
        ({"input_norm": "max"}, "input_norm = 'max'"),
        ({"preset": "huge"}, "preset = 'huge'"),
        ({"lift": "fft"}, "lift = 'fft'"),
        ({"n_rx": 0}, "n_rx = 0"),
        ({"n_rx": 12}, "12 rx; set radar.rx_positions_m"),
        ({"n_azimuth": 0}, "n_azimuth = 0"),
        ({"doppler_features": -1}, "doppler_features"),
        ({"azimuth_span_deg": 200.0}, "azimuth_span_deg"),
        ({"polar_channels": ()}, "polar_channels"),
        ({"bev_channels": (8, 16)}, "bev_channels"),
        ({"bev_full_convs": 0}, "bev_full_convs"),
        ({"encoder_channels": ()}, "encoder_channels"),
        ({"decoder_channels": (8, 0)}, "decoder_channels"),
        ({"range_strides": (2, 2)}, "range_strides"),
        ({"range_strides": (2, 2, 3, 1, 1)}, "range_strides"),
        ({"projection_channels": -1}, "projection_channels"),
        ({"bev_start_div": 3}, "bev_start_div"),
        ({"refine_blocks": -1}, "refine_blocks"),
    ],
)
def test_bad_model_config(kwargs: dict, match: str) -> None:
    with pytest.raises(ModelError, match=match):
        ModelConfig(**kwargs)


def test_bad_ablation_arguments() -> None:
    x = _rand_input()
    with pytest.raises(ModelError, match="are not indices of 2 chirps"):
        apply_input_ablation(x, (2,))
    with pytest.raises(ModelError, match="rd_ablation = 'x'"):
        apply_input_ablation(x, None, "x")
    with pytest.raises(ModelError, match="input shape"):
        apply_input_ablation(x[:, 0])
    with pytest.raises(ModelError, match="input shape"):
        apply_input_ablation(x, None, "none", n_chirps=4)


@pytest.mark.parametrize("lift", LIFTS)
def test_model_config_dict_round_trip(lift: str) -> None:
    cfg = model_config(
        "tiny", lift=lift, res_m=0.35, chirps="B", rd_ablation="range", input_norm="frame"
    )
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.to_dict()["grid"]["res_m"] == 0.35
    assert isinstance(ModelConfig.from_dict(cfg.to_dict()).geometry.rx_positions_m, tuple)
    with pytest.raises(ModelError, match="unknown key"):
        ModelConfig.from_dict({**cfg.to_dict(), "colour": 1})
    with pytest.raises(ModelError, match="unknown key"):
        ModelConfig.from_dict({**cfg.to_dict(), "geometry": {"x_m": 1.0, "colour": 1}})
    with pytest.raises(ModelError, match="invalid"):
        ModelConfig.from_dict({**cfg.to_dict(), "grid": {"res_m": -1.0}})
    with pytest.raises(ModelError, match="resolution"):
        model_config("tiny", res_m=0.0)


def test_lift_sets_its_input_norm() -> None:
    assert model_config("tiny").input_norm == "frame"
    assert model_config("tiny", lift="learned").input_norm == "rms"
    assert model_config("tiny", lift="learned", input_norm="log").input_norm == "log"
