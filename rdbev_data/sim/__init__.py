"""Physics-grounded simulator of the reference rig: scenes, LiDAR, FMCW radar, raw logs.

- Scenes (:func:`make_scene`): seeded street scenes as triangle meshes (ground with
  gentle slopes, parked and moving vehicles, buildings, walls, poles, pedestrians,
  vegetation), an ego vehicle driving a straight or gently curved road as in town
  (:func:`urban_profile`: starts, cruises, brakes, stops) or at a constant speed.
- LiDAR (:class:`LidarModel`): an Alpha Prime-like spinning scanner by open3d ray
  casting, XYZIRT scans (:class:`LidarScan`).
- Radar (:class:`RadarModel`): a DRVEGRD 152-like A/B chirp FMCW radar; scatterers seen
  from the radar origin (occlusion by ray casting) with the radar equation, incidence,
  Doppler from ego and object motion, per-rx phases exp(j 2 pi d sin(theta) / lambda) and
  chirp B's TX array factor; windowed range/Doppler responses, noise, int16 cubes
  (:class:`~rdbev_data.records.CubeFrame`).
- Truth (:class:`TruthWriter`, :func:`load_truth`): object footprints on the BEV grid
  per LiDAR scan.
- Logs (:func:`simulate`): MCAP, rosbag2, rosbag1 or pcap through the radar, LiDAR and
  sources encoders; :func:`simulate_sequence` / :class:`SequenceSim` give the same frames
  without writing.
- Rig errors (:class:`MountError`, :func:`true_radar`): logs made with a radar pose,
  clock or rx order other than the rig file's, to check a calibration against.
"""

from ._faultspec import FAULT_KEYS, parse_fault_spec
from ._lidar import LidarModel, LidarScan, LidarSimOptions
from ._objects import SurfaceClass, building, bush, pedestrian, pole, tree, vehicle, wall
from ._radar import CubeStats, RadarModel, RadarSimOptions, Scatterers
from ._rigerror import MOUNT_ERROR_KEYS, MountError, parse_mount_error, true_radar
from ._scene import (
    EGO_MOTIONS,
    Motion,
    Road,
    Scene,
    SceneOptions,
    SpeedProfile,
    Terrain,
    build_scene,
    make_scene,
    urban_profile,
)
from ._sequence import LidarEvent, RadarEvent, SequenceSim, SimOptions, simulate_sequence
from ._truth import TruthFrame, TruthWriter, load_truth
from ._writer import FORMATS, SequenceReport, SimReport, rig_errors, simulate

__all__ = [
    "EGO_MOTIONS",
    "FAULT_KEYS",
    "FORMATS",
    "MOUNT_ERROR_KEYS",
    "CubeStats",
    "LidarEvent",
    "LidarModel",
    "LidarScan",
    "LidarSimOptions",
    "Motion",
    "MountError",
    "RadarEvent",
    "RadarModel",
    "RadarSimOptions",
    "Road",
    "Scatterers",
    "Scene",
    "SceneOptions",
    "SequenceReport",
    "SequenceSim",
    "SimOptions",
    "SimReport",
    "SpeedProfile",
    "SurfaceClass",
    "Terrain",
    "TruthFrame",
    "TruthWriter",
    "build_scene",
    "building",
    "bush",
    "load_truth",
    "make_scene",
    "parse_fault_spec",
    "parse_mount_error",
    "pedestrian",
    "pole",
    "rig_errors",
    "simulate",
    "simulate_sequence",
    "tree",
    "true_radar",
    "urban_profile",
    "vehicle",
    "wall",
]
