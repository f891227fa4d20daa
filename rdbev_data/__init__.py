"""rdbev: radar machine-learning datasets from raw vehicle logs.

Stages (one subpackage each): :mod:`~rdbev_data.sources` (log readers),
:mod:`~rdbev_data.radar` (SMS cube stream), :mod:`~rdbev_data.lidar` (point clouds),
:mod:`~rdbev_data.sync`, :mod:`~rdbev_data.split`, :mod:`~rdbev_data.store` (Zarr
dataset), :mod:`~rdbev_data.labels`, :mod:`~rdbev_data.sim`, :mod:`~rdbev_data.eval`,
:mod:`~rdbev_data.model` (torch, optional); :mod:`~rdbev_data.beamform` (delay-and-sum
beamforming of cubes onto range x azimuth and the BEV grid).
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
