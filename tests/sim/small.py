"""The small rig and light simulation options that keep the simulator tests fast."""

from __future__ import annotations

from rdbev_data.config import RadarConfig, RigConfig
from rdbev_data.sim import LidarSimOptions, SimOptions

# 2 x 8 x 48 x 32 cubes (20 datagrams per frame), and one LiDAR ray in 12 of the azimuths.
SMALL_RIG = RigConfig(radar=RadarConfig(n_range=48, n_doppler=32))
LIGHT = SimOptions(lidar=LidarSimOptions(azimuth_decimation=12))
