"""Masked focal loss and the streaming AP used for validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from rdbev_data.model import StreamingAP, masked_focal_loss  # noqa: E402


def _focal(z: float, y: int, alpha: float = 0.25, gamma: float = 2.0) -> float:
    p = 1 / (1 + math.exp(-z))
    p_t = p if y else 1 - p
    a_t = alpha if y else 1 - alpha
    return -a_t * (1 - p_t) ** gamma * math.log(p_t)


def test_hand_computed_value() -> None:
    logits = torch.tensor([[2.0, -1.0], [0.5, 3.0]])
    target = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    mask = torch.tensor([[True, True], [True, False]])
    expected = (_focal(2.0, 1) + _focal(-1.0, 0) + _focal(0.5, 0)) / 3
    # spelled out for the first cell: p = 0.8808, 0.25 * 0.1192^2 * 0.1269 = 4.508e-4
    assert _focal(2.0, 1) == pytest.approx(4.508e-4, rel=1e-3)
    got = masked_focal_loss(logits, target, mask)
    assert got.item() == pytest.approx(expected, rel=1e-6)


def test_alpha_gamma_are_used() -> None:
    logits = torch.tensor([0.3, -0.7])
    target = torch.tensor([1.0, 0.0])
    mask = torch.tensor([True, True])
    got = masked_focal_loss(logits, target, mask, alpha=0.6, gamma=0.0)
    expected = (_focal(0.3, 1, 0.6, 0.0) + _focal(-0.7, 0, 0.6, 0.0)) / 2
    assert got.item() == pytest.approx(expected, rel=1e-6)


def test_cells_outside_the_mask_change_nothing() -> None:
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 8, 9, generator=g)
    target = (torch.rand(2, 8, 9, generator=g) > 0.7).float()
    mask = torch.rand(2, 8, 9, generator=g) > 0.5
    base = masked_focal_loss(logits, target, mask)
    logits2, target2 = logits.clone(), target.clone()
    logits2[~mask] = torch.randn(int((~mask).sum()), generator=g) * 100
    outside = (~mask).nonzero()[:3]
    logits2[tuple(outside.T)] = float("nan")
    target2[~mask] = 1 - target2[~mask]
    assert torch.equal(masked_focal_loss(logits2, target2, mask), base)
    # gradients vanish outside the mask
    leaf = logits.clone().requires_grad_(True)
    masked_focal_loss(leaf, target, mask).backward()
    assert leaf.grad is not None and torch.count_nonzero(leaf.grad[~mask]) == 0
    assert torch.count_nonzero(leaf.grad[mask]) > 0


def test_normalised_by_number_of_valid_cells() -> None:
    logits = torch.zeros(1, 4)
    target = torch.zeros(1, 4)
    one = masked_focal_loss(logits, target, torch.tensor([[True, False, False, False]]))
    four = masked_focal_loss(logits, target, torch.ones(1, 4, dtype=torch.bool))
    assert one.item() == pytest.approx(four.item())  # same per-cell loss, mean not sum
    assert one.item() == pytest.approx(_focal(0.0, 0))


def test_empty_mask_gives_zero_with_gradient() -> None:
    leaf = torch.randn(3, 3, requires_grad=True)
    loss = masked_focal_loss(leaf, torch.ones(3, 3), torch.zeros(3, 3, dtype=torch.bool))
    loss.backward()
    assert loss.item() == 0.0 and leaf.grad is not None


def test_streaming_ap_matches_sklearn_on_float16_scores() -> None:
    sklearn_metrics = pytest.importorskip("sklearn.metrics")
    rng = np.random.default_rng(3)
    ap = StreamingAP()
    all_p, all_t = [], []
    for _ in range(4):  # several updates, with many ties after float16 rounding
        target = rng.random((20, 30)) < 0.15
        probs = np.clip(target * 0.3 + rng.random((20, 30)) * 0.7, 0, 1)
        probs = np.round(probs, 2).astype(np.float16)
        mask = rng.random((20, 30)) < 0.8
        ap.update(probs, target, mask)
        all_p.append(probs[mask].astype(np.float64))
        all_t.append(target[mask])
    expected = sklearn_metrics.average_precision_score(np.concatenate(all_t), np.concatenate(all_p))
    assert ap.compute() == pytest.approx(expected, abs=1e-12)
    assert ap.n_cells == sum(len(t) for t in all_t)


def test_streaming_ap_edge_cases() -> None:
    ap = StreamingAP()
    assert ap.compute() is None
    ap.update(np.array([0.2, 0.9]), np.array([False, False]), np.array([True, True]))
    assert ap.compute() is None  # no positives
    ap.update(np.array([0.95]), np.array([True]), np.array([True]))
    assert ap.compute() == pytest.approx(1.0)
