"""Input ablations of the paper (Chirp Configuration Analysis, RD Structure Ablations).

Both act on the model input, a float tensor (B, chirp, 2 n_rx, range, doppler), before
the per-cell normalisation; the network is the same in every setting.
"""

from __future__ import annotations

import torch

from ..errors import ModelError
from ._config import CHIRP_MODES, RD_ABLATIONS

__all__ = ["apply_input_ablation"]

_KEEP = {"A": (0,), "B": (1,), "AB": (0, 1)}


def apply_input_ablation(
    x: torch.Tensor, chirps: str = "AB", rd_ablation: str = "none"
) -> torch.Tensor:
    """Return ``x`` (B, 2, 2 n_rx, R, D) with the chirp and RD-structure ablations applied.

    - ``chirps="A"``: chirp 1 (B) set to zero; ``"B"``: chirp 0 (A) set to zero; ``"AB"``:
      both kept.  Chirp 0 is the first stored chirp (rig ``chirp_labels[0]``, "A").
    - ``rd_ablation="doppler"``: every value replaced by its mean over the Doppler axis
      (dim -1), i.e. ``x.mean(-1, keepdim=True).expand_as(x)``; ``"range"``: the same
      over the range axis (dim -2); ``"none"``: unchanged.  The mean is taken per
      (batch, chirp, channel) over the real and imaginary parts separately.

    ``x`` itself is never modified; with no ablation it is returned as is.
    """
    if chirps not in CHIRP_MODES:
        raise ModelError(f"chirps = {chirps!r} is not one of {CHIRP_MODES!r}")
    if rd_ablation not in RD_ABLATIONS:
        raise ModelError(f"rd_ablation = {rd_ablation!r} is not one of {RD_ABLATIONS!r}")
    if x.dim() != 5 or x.shape[1] != 2:
        raise ModelError(
            f"input shape {tuple(x.shape)!r} is not (batch, 2 chirps, 2 n_rx, range, doppler)"
        )
    if chirps != "AB":
        keep = torch.zeros(2, dtype=x.dtype, device=x.device)
        keep[list(_KEEP[chirps])] = 1
        x = x * keep.view(1, 2, 1, 1, 1)
    if rd_ablation == "doppler":
        x = x.mean(dim=-1, keepdim=True).expand_as(x)
    elif rd_ablation == "range":
        x = x.mean(dim=-2, keepdim=True).expand_as(x)
    return x
