"""Network: parameter count, output shapes, normalisation, input ablations."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from rdbev_data.errors import ModelError  # noqa: E402
from rdbev_data.model import (  # noqa: E402
    ModelConfig,
    apply_input_ablation,
    build_model,
    count_parameters,
    model_config,
    normalize_rd,
)

GRID_SHAPES = {0.5: (120, 152), 0.4: (150, 190), 0.35: (172, 218)}


def test_default_parameter_count_is_pinned() -> None:
    # The paper's model has about 3.2M trainable parameters.  This number changes only
    # with a deliberate change of the default widths (then update it and say why).
    n = count_parameters(build_model(model_config("default")))
    assert n == 3_201_985
    assert abs(n - 3.2e6) / 3.2e6 < 0.10
    for res in (0.4, 0.35):  # the lateral projection grows with the grid's width
        n = count_parameters(build_model(model_config("default", res_m=res)))
        assert abs(n - 3.2e6) / 3.2e6 < 0.10


@pytest.mark.parametrize("res", sorted(GRID_SHAPES))
def test_tiny_preset_is_small(res: float) -> None:
    assert count_parameters(build_model(model_config("tiny", res_m=res))) < 450_000


def test_first_design_still_builds_from_old_checkpoint_configs() -> None:
    # Checkpoints written before range_strides / projection_channels / bev_start_div
    # existed lack those keys: they rebuild the first design (7 x 4 latent resized
    # onto (H, W) / 8), with the parameter count the tiny preset had then.
    old = model_config("tiny").to_dict()
    for key in ("range_strides", "projection_channels", "bev_start_div"):
        del old[key]
    old["latent_channels"] = 64
    model = build_model(ModelConfig.from_dict(old)).eval()
    assert model.projection is None and model.bev_sizes[0] == (15, 19)
    assert count_parameters(model) == 216_841
    with torch.no_grad():
        assert tuple(model(torch.randn(1, 2, 16, 200, 128)).shape) == (1, 120, 152)


@pytest.mark.parametrize("preset", ["default", "tiny"])
@pytest.mark.parametrize("res", sorted(GRID_SHAPES))
def test_output_shape_per_resolution(preset: str, res: float) -> None:
    torch.manual_seed(0)
    model = build_model(model_config(preset, res_m=res)).eval()
    x = torch.randn(1, 2, 16, 200, 128) * 300
    with torch.no_grad():
        y = model(x)
    assert tuple(y.shape) == (1, *GRID_SHAPES[res])
    assert torch.isfinite(y).all()


def test_model_reads_other_rd_sizes_and_batches() -> None:
    model = build_model(model_config("tiny", n_range=40, n_doppler=24)).eval()
    with torch.no_grad():
        y = model(torch.randn(3, 2, 16, 40, 24))
    assert tuple(y.shape) == (3, 120, 152)


def test_mixing_and_extractor_are_shared_by_both_chirps() -> None:
    model = build_model(model_config("tiny"))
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


def _rand_input() -> torch.Tensor:
    torch.manual_seed(1)
    return torch.randn(2, 2, 16, 6, 5)


@pytest.mark.parametrize(("chirps", "kept"), [("A", 0), ("B", 1)])
def test_single_chirp_zeroes_the_other(chirps: str, kept: int) -> None:
    x = _rand_input()
    y = apply_input_ablation(x, chirps, "none")
    assert torch.equal(y[:, kept], x[:, kept])
    assert torch.count_nonzero(y[:, 1 - kept]) == 0
    assert torch.equal(apply_input_ablation(x, "AB", "none"), x)


def test_doppler_collapse_is_mean_over_doppler_broadcast() -> None:
    x = _rand_input()
    y = apply_input_ablation(x, "AB", "doppler")
    assert y.shape == x.shape
    for d in range(x.shape[-1]):
        assert torch.allclose(y[..., d], x.mean(dim=-1), atol=1e-6)
    # range structure is kept: rows differ
    assert not torch.allclose(y[..., 0, :], y[..., 1, :])


def test_range_collapse_is_mean_over_range_broadcast() -> None:
    x = _rand_input()
    y = apply_input_ablation(x, "AB", "range")
    for r in range(x.shape[-2]):
        assert torch.allclose(y[..., r, :], x.mean(dim=-2), atol=1e-6)
    assert not torch.allclose(y[..., 0], y[..., 1])


def test_ablations_combine_and_leave_input_untouched() -> None:
    x = _rand_input()
    before = x.clone()
    y = apply_input_ablation(x, "B", "doppler")
    assert torch.equal(x, before)
    assert torch.count_nonzero(y[:, 0]) == 0
    assert torch.allclose(y[:, 1], x[:, 1].mean(-1, keepdim=True).expand_as(x[:, 1]))


@pytest.mark.parametrize(("chirps", "absent"), [("A", 1), ("B", 0)])
def test_model_ignores_the_absent_chirp(chirps: str, absent: int) -> None:
    torch.manual_seed(0)
    shape = {"n_range": 24, "n_doppler": 16}
    both = build_model(model_config("tiny", **shape)).eval()
    single = build_model(model_config("tiny", chirps=chirps, **shape)).eval()
    single.load_state_dict(both.state_dict())  # same architecture, same weights
    x = torch.randn(1, 2, 16, 24, 16) * 50
    changed = x.clone()
    changed[:, absent] = torch.randn_like(changed[:, absent])
    with torch.no_grad():
        assert torch.equal(single(x), single(changed))
        assert not torch.equal(both(x), both(changed))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"chirps": "C"}, "chirps = 'C'"),
        ({"rd_ablation": "angle"}, "rd_ablation = 'angle'"),
        ({"input_norm": "max"}, "input_norm = 'max'"),
        ({"preset": "huge"}, "preset = 'huge'"),
        ({"n_chirps": 3}, "two chirps"),
        ({"n_rx": 0}, "n_rx = 0"),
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
    with pytest.raises(ModelError, match="chirps = 'X'"):
        apply_input_ablation(x, "X")
    with pytest.raises(ModelError, match="rd_ablation = 'x'"):
        apply_input_ablation(x, "AB", "x")
    with pytest.raises(ModelError, match="input shape"):
        apply_input_ablation(x[:, 0])


def test_model_config_dict_round_trip() -> None:
    cfg = model_config("tiny", res_m=0.35, chirps="B", rd_ablation="range", input_norm="frame")
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.to_dict()["grid"]["res_m"] == 0.35
    with pytest.raises(ModelError, match="unknown key"):
        ModelConfig.from_dict({**cfg.to_dict(), "colour": 1})
    with pytest.raises(ModelError, match="invalid"):
        ModelConfig.from_dict({**cfg.to_dict(), "grid": {"res_m": -1.0}})
    with pytest.raises(ModelError, match="resolution"):
        model_config("tiny", res_m=0.0)
