"""``rdbev calibrate``: the radar's mount and its clock offset, estimated from the data.

The rig file is measured by hand and a cube-streaming radar stamps its frames on
receipt, late by a latency nobody measured; both shift the radar against the LiDAR
labels.  This package finds, per sequence and over all sequences, the radar's yaw and
its forward and lateral offset (x, y) in the LiDAR frame, the radar-LiDAR time offset
(how much later the radar's stamps are than the LiDAR's for the same instant), and
whether the radar's azimuth runs the other way round (rx order or steering sign
reversed), each estimate with an uncertainty and a verdict against the rig.

Physics, in the order they are used:

1. LiDAR ego motion (:mod:`._odometry`): consecutive scans registered by ICP give the
   ego's speed and yaw rate between them.
2. Radar ego speed (:mod:`._doppler`): the static world closes on the radar at
   ``v cos(azimuth)``, so the speed is the one whose curve in the frame's Doppler x
   azimuth power collects the most clutter.
3. Time offset (:mod:`._timing`): the lag at which the radar's speeds best match the
   LiDAR's.  Needs the speed to change (starts, stops, braking): at a constant speed
   every lag fits.
4. Mount (:mod:`._mount`): the pose at which the radar's range x azimuth power (in dB
   above each range gate's median) is highest on LiDAR-occupied cells and lowest on free
   ones, with each frame's cells moved by the ego's motion over the time between the
   LiDAR's and the radar's instants.  Needs labelled structure at several azimuths and
   ranges.  The same search on maps made with the rx order reversed tells whether the
   azimuth is mirrored.

When the data cannot support a quantity (too few frames, no speed change, structure at
too few azimuths, an unstable result) its estimate is None and its verdict
``"insufficient data"`` with the reason.  Verdicts: ``"ok"`` when the estimate is
within :data:`THRESHOLDS` or twice its uncertainty of the rig's value, else
``"recalibrate"``; :func:`calibrated_rig` applies the estimates to a rig.
"""

from ._doppler import DopplerSpeed
from ._evidence import SequenceEvidence, sequence_evidence
from ._mount import CellMask, MountFit, MountSamples, RadarMaps, fit_mount
from ._odometry import LidarMotion, OdometryOptions, ScanRegistration
from ._run import (
    INSUFFICIENT,
    QUANTITIES,
    THRESHOLDS,
    CalibrationReport,
    Estimate,
    SequenceCalibration,
    calibrate,
    calibrated_rig,
    report_problems,
    report_schema,
    write_rig,
)
from ._timing import SpeedSeries, TimeFit, fit_time_offset

__all__ = [
    "INSUFFICIENT",
    "QUANTITIES",
    "THRESHOLDS",
    "CalibrationReport",
    "CellMask",
    "DopplerSpeed",
    "Estimate",
    "LidarMotion",
    "MountFit",
    "MountSamples",
    "OdometryOptions",
    "RadarMaps",
    "ScanRegistration",
    "SequenceCalibration",
    "SequenceEvidence",
    "SpeedSeries",
    "TimeFit",
    "calibrate",
    "calibrated_rig",
    "fit_mount",
    "fit_time_offset",
    "report_problems",
    "report_schema",
    "sequence_evidence",
    "write_rig",
]
