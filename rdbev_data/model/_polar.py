"""The polar-lift RD-to-BEV network (``ModelConfig.lift = "polar"``, the default).

Why a polar lift: the angle of a return is carried by the phase differences between the
receive antennas of one RD cell, and its BEV position is (range cos az, range sin az) from
the radar.  The paper's fully learned projection (:class:`~._network.LearnedLiftNet`) has
to learn both from data: that the phase pattern across antennas means an angle, and that
a range row at an angle belongs to a different BEV row and column than the same range
straight ahead (at the edge of a 64 deg field a range r lies at x = r cos 32 deg, 15 %
nearer).  On the project's simulations it learned neither well in a few CPU minutes and
lost to a plain delay-and-sum beamformer.  Here both are given by the rig's geometry and
everything else is learned.

Per frame, input (chirp, 2 n_rx, R, D) with channels ``[re rx0.., im rx0..]``:

1. only the selected chirps (``ModelConfig.chirps``) go on, each processed by the
   same weights; the input ablations (:func:`~._ablation.apply_input_ablation`) and
   the input normalisation (:func:`~._network.normalize_rd`, "frame" by default: one
   divisor per frame and chirp, so cells keep their relative strength);
2. rx mixing: a 1x1 convolution from the 2 n_rx real channels to the real and imaginary
   parts of ``n_azimuth`` beams, initialised as Bartlett beams
   ``y_k = (1 / n_rx) sum_n conj(a_n(theta_k)) x_n`` with the rig's steering vectors
   (:func:`rdbev_data.beamform.steering_vectors`, per-rx calibration included) at angles
   uniform over +-``azimuth_span_deg`` / 2, trained with the rest unless
   ``learn_mixing`` is false; then the beam power ``|y_k|^2`` per RD cell;
3. Doppler reduction per beam and range gate: ``log(mean_d P + eps)`` (the beamformer's
   power summed over Doppler), ``log(max_d P + eps)`` and ``doppler_features`` learned
   linear projections of ``log(P + eps)`` over the Doppler bins (where the radial speed
   of static clutter, ego speed times cos azimuth, and moving objects show);
4. the chirps' features are stacked and a range x azimuth CNN (``polar_channels``, 3x3
   convolutions) processes them on the polar grid;
5. lift: every BEV cell takes the bilinear sample of those features at its own range
   gate and azimuth from the radar (the rig's x, y and yaw in the LiDAR frame, as the
   labels' HFOV: :func:`rdbev_data.labels.radar_polar_grid`); cells beyond the last gate
   or the beams get zeros; three geometry channels are added (inside the HFOV and
   range, range / 60 m, azimuth / 32 deg);
6. a BEV encoder-decoder (``bev_channels`` at full, half and quarter resolution, a
   global-context term at the coarsest, skip connections) and a 1x1 head giving one
   occupancy logit per cell.

Every convolution is followed by GroupNorm and SiLU.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..beamform import steering_vectors
from ..errors import ModelError
from ..labels import radar_polar_grid
from ._ablation import apply_input_ablation
from ._config import ModelConfig
from ._network import ConvBlock, LiftNet, normalize_rd

POWER_EPS = 1e-4
"""Added to the beam power (in units of the frame's mean cell power) before the log."""


def beam_angles_deg(config: ModelConfig) -> np.ndarray:
    """float64 (n_azimuth,) beam azimuths in degrees (radar frame, positive left)."""
    half = config.azimuth_span_deg / 2
    return np.linspace(-half, half, config.n_azimuth)


def _bartlett_weights(config: ModelConfig) -> torch.Tensor:
    """float32 (2 K, 2 n_rx, 1, 1): rows 0..K-1 give Re y_k, rows K..2K-1 Im y_k of
    ``y_k = (1 / n) sum_n conj(a_kn) x_n`` on channels ``[re x, im x]``."""
    a = steering_vectors(config.geometry.radar(), np.deg2rad(beam_angles_deg(config)))
    n, k = config.n_rx, config.n_azimuth
    w = np.zeros((2 * k, 2 * n), np.float32)
    # conj(a) x = (ar xr + ai xi) + j (ar xi - ai xr)
    w[:k, :n], w[:k, n:] = a.real / n, a.imag / n
    w[k:, :n], w[k:, n:] = -a.imag / n, a.real / n
    return torch.from_numpy(w)[:, :, None, None]


def _lift_tensors(config: ModelConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """The grid_sample grid (1, H, W, 2) of each BEV cell into the (range, beam) feature
    map, and the geometry channels (1, 3, H, W)."""
    radar = config.geometry.radar()
    range_m, azimuth_deg = radar_polar_grid(config.grid, radar)
    gate = range_m / radar.range_gate_m
    half = config.azimuth_span_deg / 2
    beam = (azimuth_deg + half) / (2 * half) * (config.n_azimuth - 1)
    # align_corners=True: -1 and +1 are the centres of the first and last gate / beam.
    gx = 2 * beam / (config.n_azimuth - 1) - 1
    gy = 2 * gate / (config.n_range - 1) - 1
    grid = torch.from_numpy(np.stack([gx, gy], axis=-1).astype(np.float32))[None]
    inside = (np.abs(azimuth_deg) <= radar.hfov_deg / 2) & (gate <= config.n_range - 1)
    extra = np.stack([inside, range_m / 60.0, azimuth_deg / 32.0]).astype(np.float32)
    return grid, torch.from_numpy(extra)[None]


class PolarLiftNet(LiftNet):
    """RD cube -> BEV occupancy logits through beams and a polar lift (module docstring).

    ``forward(x)``: x float (B, n_chirps, 2 n_rx, R, D) -> logits float (B, H, W) with
    (H, W) = ``config.grid.shape``.
    """

    lift_grid: torch.Tensor
    geometry: torch.Tensor
    chirp_index: torch.Tensor

    lift = "polar"

    def __init__(self, config: ModelConfig) -> None:
        super().__init__(config)
        c = config
        k = c.n_azimuth
        self.mix = nn.Conv2d(2 * c.n_rx, 2 * k, 1, bias=False)
        with torch.no_grad():
            self.mix.weight.copy_(_bartlett_weights(c))
        self.mix.weight.requires_grad_(c.learn_mixing)
        self.doppler: nn.Linear | None = None
        if c.doppler_features:
            self.doppler = nn.Linear(c.n_doppler, c.doppler_features)
            nn.init.normal_(self.doppler.weight, 0.0, 1.0 / c.n_doppler)
        per_chirp = 2 + c.doppler_features
        width = per_chirp * len(c.chirp_indices)
        layers: list[nn.Module] = []
        for out in c.polar_channels:
            layers.append(ConvBlock(width, out))
            width = out
        self.polar = nn.Sequential(*layers)
        grid, extra = _lift_tensors(c)
        self.register_buffer("lift_grid", grid, persistent=False)
        self.register_buffer("geometry", extra, persistent=False)
        full, half, quarter = c.bev_channels
        width += extra.shape[1]
        self.enc1 = nn.Sequential(
            ConvBlock(width, full), *[ConvBlock(full, full) for _ in range(c.bev_full_convs - 1)]
        )
        self.enc2 = nn.Sequential(ConvBlock(full, half, stride=2), ConvBlock(half, half))
        self.enc3 = nn.Sequential(ConvBlock(half, quarter, stride=2), ConvBlock(quarter, quarter))
        self.context = nn.Conv2d(quarter, quarter, 1)
        self.dec2 = nn.Sequential(ConvBlock(quarter + half, half), ConvBlock(half, half))
        self.dec1 = nn.Sequential(
            ConvBlock(half + full, full),
            *[ConvBlock(full, full) for _ in range(c.bev_full_convs - 1)],
        )
        self.head = self.occupancy_head(full)
        self.register_buffer(
            "chirp_index", torch.tensor(c.chirp_indices, dtype=torch.long), persistent=False
        )

    def polar_features(self, x: torch.Tensor) -> torch.Tensor:
        """(B, n_chirps, 2 n_rx, R, D) -> (B, F, R, n_azimuth) range x azimuth features
        before the polar CNN (steps 1-3 of the module docstring)."""
        c = self.config
        if x.dim() != 5 or x.shape[1] != c.n_chirps:
            raise ModelError(
                f"input shape {tuple(x.shape)!r} is not (batch, {c.n_chirps} chirps, "
                "2 n_rx, range, doppler)"
            )
        # Ablation and normalisation act per chirp, so the unselected chirps can go first.
        x = x.index_select(1, self.chirp_index)
        x = apply_input_ablation(x, None, c.rd_ablation)
        x = normalize_rd(x, c.n_rx, mode=c.input_norm)
        batch, chirps, channels, r, d = x.shape
        beams = self.mix(x.reshape(batch * chirps, channels, r, d))
        k = c.n_azimuth
        # |y_k|^2 = Re^2 + Im^2 as one sum over a view: no slice copies in the backward
        # pass, which cost a fifth of a CPU training step on the full (K, R, D) tensor.
        power = beams.view(batch * chirps, 2, k, r, d).square().sum(dim=1)  # (B C, K, R, D)
        feats = [
            torch.log(power.mean(dim=-1) + POWER_EPS),
            torch.log(power.amax(dim=-1) + POWER_EPS),
        ]
        stacked = torch.stack(feats, dim=1)  # (B C, 2, K, R)
        if self.doppler is not None:
            learned = self.doppler(torch.log(power + POWER_EPS))  # (B C, K, R, G)
            stacked = torch.cat([stacked, learned.permute(0, 3, 1, 2)], dim=1)
        stacked = stacked.reshape(batch, -1, k, r)
        return stacked.transpose(2, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        polar = self.polar(self.polar_features(x))
        batch = polar.shape[0]
        bev = F.grid_sample(
            polar,
            self.lift_grid.expand(batch, -1, -1, -1),
            mode="bilinear",
            padding_mode="zeros",
            align_corners=True,
        )
        bev = torch.cat([bev, self.geometry.expand(batch, -1, -1, -1)], dim=1)
        e1 = self.enc1(bev)
        e2 = self.enc2(e1)
        e3 = self.enc3(e2)
        e3 = e3 + self.context(e3.mean(dim=(2, 3), keepdim=True))
        up = F.interpolate(e3, size=e2.shape[-2:], mode="bilinear", align_corners=False)
        d2 = self.dec2(torch.cat([up, e2], dim=1))
        up = F.interpolate(d2, size=e1.shape[-2:], mode="bilinear", align_corners=False)
        d1 = self.dec1(torch.cat([up, e1], dim=1))
        return self.head(d1).squeeze(1)
