"""Masked sigmoid focal loss (paper: Visibility-Aware Supervision; Lin et al. 2017).

For a cell with logit z, target y in {0, 1} and p = sigmoid(z):

    p_t     = p if y = 1 else 1 - p
    alpha_t = alpha if y = 1 else 1 - alpha
    FL      = -alpha_t (1 - p_t)^gamma log(p_t)

with alpha = 0.25 and gamma = 2 by default.  The loss of a batch is the sum of FL over
the cells of M_sup (label state >= 2) divided by the number of M_sup cells in the batch
(at least 1), so cells outside M_sup (outside the HFOV or unknown) never contribute and
a batch with more supervised cells does not weigh more.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def masked_focal_loss(
    logits: torch.Tensor,
    target: torch.Tensor,
    mask: torch.Tensor,
    alpha: float = 0.25,
    gamma: float = 2.0,
) -> torch.Tensor:
    """Mean sigmoid focal loss over the cells where ``mask`` is true.

    ``logits``, ``target`` (0/1 float) and ``mask`` (bool) share one shape, e.g.
    (B, H, W).  Returns a scalar; 0 (with gradient) when the mask is empty.
    Values outside the mask (even NaN logits) do not change the result.
    """
    mask = mask.bool()
    z = torch.where(mask, logits.float(), torch.zeros_like(logits, dtype=torch.float32))
    y = torch.where(mask, target.float(), torch.zeros_like(z))
    ce = F.binary_cross_entropy_with_logits(z, y, reduction="none")  # = -log(p_t)
    p = torch.sigmoid(z)
    p_t = p * y + (1 - p) * (1 - y)
    alpha_t = alpha * y + (1 - alpha) * (1 - y)
    loss = alpha_t * (1 - p_t).pow(gamma) * ce
    total = torch.where(mask, loss, torch.zeros_like(loss)).sum()
    return total / mask.sum().clamp(min=1)
