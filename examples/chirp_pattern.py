"""The transmit power pattern of each chirp over the radar's field of view.

    python examples/chirp_pattern.py [--rig rig.toml]

Chirp A transmits from one TX, chirp B (in the default rig) from all six at once, in
phase.  The received power of a scatterer at azimuth az scales with |AF(sin az)|^2,
AF(u) = sum over the chirp's TX of exp(j 2 pi u d_tx / lambda) (what the simulator
applies, ``rdbev_data.sim.RadarModel.array_factor``).  With TX 4 lambda apart that
pattern is a comb: grating lobes of |AF|^2 = 36 at the angles where the path differences
are whole wavelengths, and deep nulls between them.  The script prints, per chirp, the
peak and mean of |AF|^2 over the HFOV, the angles of the lobes and the share of the
HFOV where the chirp receives less power than a single TX would (|AF|^2 < 1).
"""

from __future__ import annotations

import argparse

import numpy as np

from rdbev_data.config import load_rig
from rdbev_data.sim import RadarModel


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rig", help="rig.toml (default: the built-in DRVEGRD 152 rig)")
    args = parser.parse_args()
    rig = load_rig(args.rig)
    radar = RadarModel(rig.radar)
    half = rig.radar.hfov_deg / 2
    az = np.linspace(-half, half, 6401)
    for c, label in enumerate(rig.radar.chirp_labels):
        gain = np.abs(radar.array_factor(c, np.sin(np.deg2rad(az)))) ** 2
        peaks = (gain[1:-1] > gain[:-2]) & (gain[1:-1] >= gain[2:])
        lobes = az[1:-1][peaks & (gain[1:-1] > 0.5 * gain.max())]
        where = ", ".join(f"{a:+.1f}" for a in lobes) + " deg" if len(lobes) else "none (flat)"
        print(
            f"chirp {label}: {len(rig.radar.chirp_tx[c])} TX, |AF|^2 over +-{half:g} deg: "
            f"peak {gain.max():.1f}, mean {gain.mean():.1f}, below 1 on "
            f"{100 * np.mean(gain < 1 - 1e-9):.0f} % of the HFOV, lobes: {where}"
        )


if __name__ == "__main__":
    main()
