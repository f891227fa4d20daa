"""The networks' shared parts, and the paper's RD-to-BEV network with its fully learned
projection (``ModelConfig.lift = "learned"``; Pre-Beamforming RD-to-BEV Learning
Network).  The default lift is the polar one (:mod:`._polar`); :func:`build_model`
builds either.

Convolutions only: no angle FFT, no geometric projection.  Per frame the input is a float
tensor (n_chirps, 2 n_rx, R, D), channels ``[re rx0..rx7, im rx0..rx7]`` per chirp.

1. input ablations (:func:`~._ablation.apply_input_ablation`; chirps not selected are
   zeroed, as in the paper's single-chirp setting);
2. per RD cell and chirp: ``x / (sqrt(mean_rx(re^2 + im^2)) + eps)`` (the paper;
   ``input_norm="frame"`` divides by the RMS over the whole chirp instead, ``"log"``
   keeps the paper's form and scales each cell by its log strength, see
   :func:`normalize_rd`);
3. a 1x1 Rx->K mixing conv, the same weights for both chirps;
4. a per-chirp feature extractor (two 3x3 convs), shared by both chirps;
5. concatenation of the chirps + 1x1 fusion conv;
6. an RD encoder: per width a 3x3 conv with stride (range_strides[k], 2) and a 3x3
   conv; with the presets' strides (2, 2, 1, 1 and 1 for the latent) 200 x 128 RD cells
   become 50 range rows (about 1.2 m each) x 4 Doppler columns;
7. a BEV projection encoder-decoder: a strided conv to a small latent plus a global
   context term (1x1 conv of its spatial mean, added everywhere); then (presets) a dense
   projection: per range row one 1x1 map of all channels and Doppler columns to
   ``projection_channels`` features at each of the W / 4 lateral BEV positions, which is
   where the network can put what the channels encode (the angle, from the
   inter-antenna phase) at a lateral position; a bilinear resize of the range axis to
   H / 4 rows; two coordinate channels (cell x and y scaled to [-1, 1]); then per
   decoder width a bilinear resize to the next BEV size ((H, W) / 4, / 2, / 1, / 1) and
   two 3x3 convs.  (``projection_channels=0``, ``bev_start_div=8`` and range stride 2
   everywhere give the first design of rdbev 0.1: a 7 x 4 latent resized onto
   (H, W) / 8, whose 9 m range rows left the tiny model below the range-energy
   baseline.)  The projection is shared by all range rows, so the lateral position an
   angle feature is written to cannot depend on range, while y = r sin(azimuth) does;
   and range rows are resized onto BEV x rows, while x = r cos(azimuth).  Both are why
   this lift lost to a delay-and-sum beamformer on the project's simulations and the
   polar lift (:mod:`._polar`) is the default;
8. residual BEV refinement blocks and a 1x1 head giving one occupancy logit per cell.

Every conv is followed by GroupNorm and SiLU (GroupNorm because batches are small).
"""

from __future__ import annotations

import math
from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import nn

from ._ablation import apply_input_ablation
from ._config import ModelConfig

NORM_EPS = 1e-6
# Prior occupancy probability for the head's bias (as in the focal-loss paper): the first
# steps then start near the true (small) positive fraction instead of p = 0.5.
PRIOR_P = 0.01


def normalize_rd(
    x: torch.Tensor, n_rx: int, eps: float = NORM_EPS, mode: str = "rms"
) -> torch.Tensor:
    """Normalise the input amplitude.

    ``x``: (B, chirp, 2 n_rx, R, D) with channels ``[re 0..n_rx-1, im 0..n_rx-1]``.

    - ``mode="rms"`` (the paper): ``x / (sqrt(mean_rx(re^2 + im^2)) + eps)`` per RD cell
      and chirp (an all-zero cell stays zero).
    - ``mode="frame"``: the same with the mean taken over the antennas and every RD cell
      of the chirp, one divisor per (frame, chirp).
    - ``mode="log"``: the paper's per-cell normalisation, then each cell scaled by
      ``log1p(a / a_frame)``, its RMS amplitude ``a`` against the chirp's mean cell
      amplitude: the inter-antenna phases stay exactly as with "rms" and the cell keeps
      its strength on a log scale (noise about 0.7, a target 40 dB up about 4.6).
    """
    re, im = x[:, :, :n_rx], x[:, :, n_rx:]
    power = re * re + im * im
    if mode == "frame":
        return x / (power.mean(dim=(2, 3, 4), keepdim=True).sqrt() + eps)
    rms = power.mean(dim=2, keepdim=True).sqrt()
    unit = x / (rms + eps)
    if mode == "rms":
        return unit
    level = rms.mean(dim=(3, 4), keepdim=True)
    return unit * torch.log1p(rms / (level + eps))


def _groups(channels: int) -> int:
    for groups in (8, 4, 2):
        if channels % groups == 0:
            return groups
    return 1


class ConvBlock(nn.Sequential):
    """k x k conv (no bias) + GroupNorm + SiLU."""

    def __init__(
        self, c_in: int, c_out: int, kernel: int = 3, stride: int | tuple[int, int] = 1
    ) -> None:
        super().__init__(
            nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=kernel // 2, bias=False),
            nn.GroupNorm(_groups(c_out), c_out),
            nn.SiLU(inplace=True),
        )


class ResidualBlock(nn.Module):
    """Two 3x3 convs with a skip connection (BEV refinement)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = ConvBlock(channels, channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1, bias=False)
        self.norm2 = nn.GroupNorm(_groups(channels), channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.silu(x + self.norm2(self.conv2(self.conv1(x))))


class LiftNet(nn.Module):
    """What both lifts share: the :class:`ModelConfig` they are built from, which must
    name the subclass's ``lift``, and the occupancy head."""

    lift: ClassVar[str]

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        if config.lift != self.lift:
            raise ValueError(f"{type(self).__name__} needs lift {self.lift!r}, got {config.lift!r}")
        self.config = config

    @staticmethod
    def occupancy_head(width: int) -> nn.Conv2d:
        """A 1x1 conv from ``width`` channels to one logit per cell, its bias at the prior
        :data:`PRIOR_P`."""
        head = nn.Conv2d(width, 1, 1)
        if head.bias is not None:
            nn.init.constant_(head.bias, -math.log((1 - PRIOR_P) / PRIOR_P))
        return head


class LearnedLiftNet(LiftNet):
    """RD cube -> BEV occupancy logits with the paper's learned projection; see the module
    docstring for the layers.

    ``forward(x)``: x float (B, n_chirps, 2 n_rx, R, D) -> logits float (B, H, W) with
    (H, W) = ``config.grid.shape``.
    """

    lift = "learned"

    def __init__(self, config: ModelConfig) -> None:
        super().__init__(config)
        c = config
        self.mix = nn.Conv2d(2 * c.n_rx, c.mix_channels, 1)
        self.extractor = nn.Sequential(
            ConvBlock(c.mix_channels, c.feature_channels),
            ConvBlock(c.feature_channels, c.feature_channels),
        )
        self.fusion = ConvBlock(c.n_chirps * c.feature_channels, c.fused_channels, kernel=1)
        stages: list[nn.Module] = []
        width = c.fused_channels
        strides = [(r, 2) for r in c.range_strides]
        for out, stride in zip(c.encoder_channels, strides, strict=False):
            stages += [ConvBlock(width, out, stride=stride), ConvBlock(out, out)]
            width = out
        self.rd_encoder = nn.Sequential(*stages)
        self.latent = nn.Sequential(
            ConvBlock(width, c.latent_channels, stride=strides[-1]),
            ConvBlock(c.latent_channels, c.latent_channels),
        )
        self.context = nn.Conv2d(c.latent_channels, c.latent_channels, 1)
        height, width_cells = c.grid.shape
        n = len(c.decoder_channels)
        self.bev_sizes = [
            (
                math.ceil(height / max(1, c.bev_start_div >> k)),
                math.ceil(width_cells / max(1, c.bev_start_div >> k)),
            )
            for k in range(n)
        ]
        self.projection: nn.Module | None = None
        width = c.latent_channels
        if c.projection_channels:
            doppler = c.n_doppler
            for _ in strides:
                doppler = math.ceil(doppler / 2)
            lateral = c.projection_channels * self.bev_sizes[0][1]
            self.projection = nn.Sequential(
                nn.Conv1d(c.latent_channels * doppler, lateral, 1, bias=False),
                nn.GroupNorm(_groups(lateral), lateral),
                nn.SiLU(inplace=True),
            )
            width = c.projection_channels
        width += 2  # + coordinate channels
        self.decoder = nn.ModuleList()
        for out in c.decoder_channels:
            self.decoder.append(nn.Sequential(ConvBlock(width, out), ConvBlock(out, out)))
            width = out
        self.refine = nn.Sequential(*[ResidualBlock(width) for _ in range(c.refine_blocks)])
        self.head = self.occupancy_head(width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        c = self.config
        batch = x.shape[0]
        x = apply_input_ablation(x, c.chirp_indices, c.rd_ablation, c.n_chirps)
        x = normalize_rd(x, c.n_rx, mode=c.input_norm)
        r, d = x.shape[-2:]
        per_chirp = x.reshape(batch * c.n_chirps, 2 * c.n_rx, r, d)
        feats = self.extractor(self.mix(per_chirp))
        feats = feats.reshape(batch, c.n_chirps * c.feature_channels, r, d)
        z = self.latent(self.rd_encoder(self.fusion(feats)))
        z = z + self.context(z.mean(dim=(2, 3), keepdim=True))
        if self.projection is not None:
            z = self._project(z)
        z = F.interpolate(z, size=self.bev_sizes[0], mode="bilinear", align_corners=False)
        z = torch.cat([z, _coordinates(z)], dim=1)
        for size, stage in zip(self.bev_sizes, self.decoder, strict=True):
            if z.shape[-2:] != size:
                z = F.interpolate(z, size=size, mode="bilinear", align_corners=False)
            z = stage(z)
        return self.head(self.refine(z)).squeeze(1)

    def _project(self, z: torch.Tensor) -> torch.Tensor:
        """(B, C, R', D') -> (B, P, R', W0): per range row, one 1x1 map of all channels
        and Doppler columns to P channels at each of the W0 lateral BEV positions."""
        batch, channels, rows, cols = z.shape
        p = self.config.projection_channels
        flat = z.permute(0, 1, 3, 2).reshape(batch, channels * cols, rows)
        lateral = self.projection(flat)  # type: ignore[misc]
        return lateral.reshape(batch, p, -1, rows).permute(0, 1, 3, 2)


def _coordinates(z: torch.Tensor) -> torch.Tensor:
    """(B, 2, h, w): BEV row (x, forward) and column (y, lateral) positions in [-1, 1]."""
    batch, _, h, w = z.shape
    rows = torch.linspace(-1.0, 1.0, h, device=z.device, dtype=z.dtype)
    cols = torch.linspace(-1.0, 1.0, w, device=z.device, dtype=z.dtype)
    grid = torch.stack(torch.meshgrid(rows, cols, indexing="ij"))
    return grid.unsqueeze(0).expand(batch, -1, -1, -1)


def build_model(config: ModelConfig) -> nn.Module:
    """A freshly initialised network of ``config.lift``: :class:`~._polar.PolarLiftNet`
    or :class:`LearnedLiftNet` (seed torch first for reproducible weights)."""
    if config.lift == "polar":
        from ._polar import PolarLiftNet

        return PolarLiftNet(config)
    return LearnedLiftNet(config)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
