"""Training-time augmentation: the lateral mirror (``--augment mirror``).

Mirroring the scene about the vehicle's forward axis (y -> -y) keeps every range and
radial velocity and negates the sine of every azimuth.  For antennas along one line,
a target at azimuth theta reaches antenna n with phase ``k p_n sin(theta)``, so the
mirrored scene's RD cube is the complex conjugate of the original at every RD cell, up
to one common phase per cell (which carries no geometry).  The mirrored sample is
therefore ``(conj(rd), labels flipped along y)``: negate the imaginary channels and
flip the BEV grid's columns.

This holds when the radar looks straight ahead from the grid's centre line and the
grid is symmetric in y; :func:`mirror_check` says why a rig does not qualify.
"""

from __future__ import annotations

import math

import torch

from ..config import GridSpec, RigConfig

# How far from the mirror-symmetric mounting a rig may be for the mirror to be used:
# a lateral offset of a quarter cell and half a degree of yaw move a target at 60 m by
# about half a cell.
_MAX_YAW_DEG = 0.5


def mirror_check(rig: RigConfig, grid: GridSpec) -> str | None:
    """``None`` when the lateral mirror is exact enough for ``rig`` on ``grid``, else the
    reason it is not (for an error message)."""
    radar = rig.radar
    if not math.isclose(grid.y_min_m, -grid.y_max_m, abs_tol=1e-9):
        return f"the BEV grid's y range [{grid.y_min_m:g}, {grid.y_max_m:g}] m is not symmetric"
    if abs(radar.y_m) > grid.res_m / 4:
        return f"the radar is mounted {radar.y_m:g} m off the centre line (y)"
    if abs(radar.yaw_deg) > _MAX_YAW_DEG:
        return f"the radar is yawed {radar.yaw_deg:g} deg"
    return None


def mirror_batch(
    x: torch.Tensor, labels: dict[str, torch.Tensor], flip: torch.Tensor, n_rx: int
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Mirror the samples of a batch where ``flip`` (B,) bool is true.

    ``x``: (B, chirp, 2 n_rx, R, D), channels ``[re 0..n_rx-1, im 0..n_rx-1]``; ``labels``:
    tensors (B, H, W) with W along y (target, sup, ...).  Returns new tensors; the
    inputs are not modified.
    """
    if not bool(flip.any()):
        return x, labels
    sign = torch.ones(x.shape[0], 1, 2 * n_rx, 1, 1, dtype=x.dtype, device=x.device)
    sign[flip, :, n_rx:] = -1
    mirrored = {
        key: torch.where(flip.view(-1, 1, 1).to(value.device), value.flip(-1), value)
        for key, value in labels.items()
    }
    return x * sign, mirrored
