"""Input ablations of the paper (Chirp Configuration Analysis, RD Structure Ablations).

Both act on the model input, a float tensor (B, chirp, 2 n_rx, range, doppler), before
the normalisation; the network is the same in every setting.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from ..errors import ModelError
from ._config import RD_ABLATIONS


def apply_input_ablation(
    x: torch.Tensor,
    keep: Sequence[int] | None = None,
    rd_ablation: str = "none",
    n_chirps: int | None = None,
) -> torch.Tensor:
    """Return ``x`` (B, n_chirps, 2 n_rx, R, D) with the chirp and RD-structure ablations
    applied.

    - ``keep``: the chirp indices kept; every other chirp is set to zero (the paper's
      single-chirp setting: "the absent chirp input is set to zero while keeping the
      chirp fusion module unchanged").  None keeps all.
    - ``rd_ablation="doppler"``: every value replaced by its mean over the Doppler axis
      (dim -1), i.e. ``x.mean(-1, keepdim=True).expand_as(x)``; ``"range"``: the same
      over the range axis (dim -2); ``"none"``: unchanged.  The mean is taken per
      (batch, chirp, channel) over the real and imaginary parts separately.
    - ``n_chirps``: when given, ``x`` must have that many chirps.

    ``x`` itself is never modified; with no ablation it is returned as is.
    """
    if rd_ablation not in RD_ABLATIONS:
        raise ModelError(f"rd_ablation = {rd_ablation!r} is not one of {RD_ABLATIONS!r}")
    if x.dim() != 5 or (n_chirps is not None and x.shape[1] != n_chirps):
        want = "n_chirps" if n_chirps is None else str(n_chirps)
        raise ModelError(
            f"input shape {tuple(x.shape)!r} is not (batch, {want} chirps, 2 n_rx, range, doppler)"
        )
    chirps = x.shape[1]
    if keep is not None and sorted(set(keep)) != list(range(chirps)):
        if not keep or min(keep) < 0 or max(keep) >= chirps:
            raise ModelError(f"chirps {list(keep)!r} are not indices of {chirps} chirps")
        mask = torch.zeros(chirps, dtype=x.dtype, device=x.device)
        mask[list(keep)] = 1
        x = x * mask.view(1, chirps, 1, 1, 1)
    if rd_ablation == "doppler":
        x = x.mean(dim=-1, keepdim=True).expand_as(x)
    elif rd_ablation == "range":
        x = x.mean(dim=-2, keepdim=True).expand_as(x)
    return x
