"""A rig that is not what its rig file says: radar mount error, clock offset, mirrored rx.

Real rigs are measured by hand and their radar has no clock shared with the logger, so
simulations can be made "wrong" on purpose (``rdbev simulate --mount-error ...
--clock-offset-ms ... --mirror-rx``): the logs are made with the true radar pose, clock
and antenna order, while the ``rig.toml`` written beside them states the nominal ones.
:func:`true_radar` is the radar the simulator really uses.

- Mount error: the radar sits ``x_m``, ``y_m`` metres further along the LiDAR's x and y
  axes and is turned ``yaw_deg`` further to the left than the rig says.
- Clock offset: the radar's stamps (receive and header times) are ``clock_offset_s``
  later than the instant the radar measured, on top of the link latency.
- Mirrored rx: the cube's rx channels come in the reverse order of the rig's
  ``rx_positions_m`` (as if the sensor or its driver numbered them the other way), so a
  beamformer that trusts the rig sees the scene mirrored in azimuth.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..config import RadarConfig
from ..errors import SimError
from ._keyvalues import parse_key_values

__all__ = ["MOUNT_ERROR_KEYS", "MountError", "parse_mount_error", "true_radar"]

MOUNT_ERROR_KEYS = ("yaw_deg", "x_m", "y_m")


@dataclass(frozen=True)
class MountError:
    """How far the true radar pose is from the rig's (LiDAR frame; degrees, metres)."""

    yaw_deg: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0

    def __post_init__(self) -> None:
        for key in MOUNT_ERROR_KEYS:
            value = getattr(self, key)
            if not math.isfinite(value):
                raise SimError(f"mount error {key} = {value!r} must be a finite number")
        if abs(self.yaw_deg) > 30.0 or abs(self.x_m) > 5.0 or abs(self.y_m) > 5.0:
            raise SimError(
                f"mount error {dataclasses.asdict(self)!r} is out of range: |yaw_deg| <= 30, "
                "|x_m| <= 5 and |y_m| <= 5 (a mis-measured rig, not another one)"
            )

    @property
    def is_zero(self) -> bool:
        return self.yaw_deg == 0.0 and self.x_m == 0.0 and self.y_m == 0.0


def parse_mount_error(text: str) -> MountError:
    """``"yaw_deg=2,y_m=0.3"`` -> :class:`MountError` (keys: yaw_deg, x_m, y_m; the
    ones left out are 0)."""
    example = "yaw_deg=2,y_m=0.3"
    keys = {key: key for key in MOUNT_ERROR_KEYS}
    values = parse_key_values(text, "mount error", keys, example)
    if not values:
        raise SimError(f"no mount error in {text!r}; give e.g. {example}")
    return MountError(**values)


def true_radar(nominal: RadarConfig, error: MountError, mirror_rx: bool) -> RadarConfig:
    """The radar the logs are made with: ``nominal`` moved and turned by ``error``, its
    rx positions in reverse order when ``mirror_rx``."""
    rx = tuple(reversed(nominal.rx_positions_m)) if mirror_rx else nominal.rx_positions_m
    return dataclasses.replace(
        nominal,
        x_m=nominal.x_m + error.x_m,
        y_m=nominal.y_m + error.y_m,
        yaw_deg=nominal.yaw_deg + error.yaw_deg,
        rx_positions_m=rx,
    )
