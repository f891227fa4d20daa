"""The lateral-mirror augmentation: exact on the simulator's physics, refused on rigs
where it is not, and applied to the chosen samples only."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from rdbev_data.config import GridSpec, default_rig  # noqa: E402
from rdbev_data.model import mirror_batch, mirror_check  # noqa: E402
from rdbev_data.sim._radar import RadarModel, RadarSimOptions  # noqa: E402


def _cube(model: RadarModel, y_m: float) -> np.ndarray:
    scat = model.point_scatterers(np.array([[20.0, y_m, 0.0]]), np.array([10.0]), np.array([-3.0]))
    cube, _ = model.synthesize(scat, np.random.default_rng(0), leakage=False)
    return cube[..., 0].astype(np.float64) + 1j * cube[..., 1].astype(np.float64)


def test_mirrored_target_is_the_conjugate_up_to_one_phase_per_cell() -> None:
    radar = default_rig().radar
    model = RadarModel(radar, RadarSimOptions(noise_rms_counts=0.0))
    left, right = _cube(model, 7.0), _cube(model, -7.0)
    power = (np.abs(left) ** 2).sum(axis=1)  # (chirp, R, D)
    for chirp in range(radar.n_chirps):
        r, d = np.unravel_index(np.argmax(power[chirp]), power[chirp].shape)
        a, b = left[chirp, :, r, d], right[chirp, :, r, d]
        # |<conj(a), b>| = |a| |b| only if b = conj(a) times one common phase
        coherence = abs(np.vdot(np.conj(a), b)) / (np.linalg.norm(a) * np.linalg.norm(b))
        assert coherence > 0.999
        # and a mirrored target is not simply the same vector (the test can fail)
        same = abs(np.vdot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b))
        assert same < 0.9


def test_mirror_batch_flips_only_the_chosen_samples() -> None:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(3, 2, 16, 4, 5, generator=g)
    target = torch.rand(3, 6, 7, generator=g)
    sup = torch.rand(3, 6, 7, generator=g) > 0.5
    flip = torch.tensor([True, False, True])
    before = (x.clone(), target.clone(), sup.clone())
    y, labels = mirror_batch(x, {"target": target, "sup": sup}, flip, 8)
    for i, flipped in enumerate(flip.tolist()):
        if flipped:
            assert torch.equal(y[i, :, :8], x[i, :, :8])
            assert torch.equal(y[i, :, 8:], -x[i, :, 8:])
            assert torch.equal(labels["target"][i], target[i].flip(-1))
            assert torch.equal(labels["sup"][i], sup[i].flip(-1))
        else:
            assert torch.equal(y[i], x[i])
            assert torch.equal(labels["target"][i], target[i])
    assert torch.equal(x, before[0]) and torch.equal(target, before[1])
    assert torch.equal(sup, before[2])


def test_mirror_check_accepts_the_reference_rig_and_names_what_breaks_it() -> None:
    rig = default_rig()
    grid = GridSpec(res_m=0.5)
    assert mirror_check(rig, grid) is None
    offset = dataclasses.replace(rig, radar=dataclasses.replace(rig.radar, y_m=0.6))
    assert "off the centre line" in (mirror_check(offset, grid) or "")
    yawed = dataclasses.replace(rig, radar=dataclasses.replace(rig.radar, yaw_deg=3.0))
    assert "yawed" in (mirror_check(yawed, grid) or "")
    lopsided = GridSpec(res_m=0.5, y_min_m=-30.0, y_max_m=38.0)
    assert "not symmetric" in (mirror_check(rig, lopsided) or "")
