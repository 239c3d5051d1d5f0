"""LiDAR ESDF core (ROS-free): local ground estimation, rolling log-odds map, exact signed 2D EDT.

Public API (stable; the GSplat ESDF reuses the ground estimator and the signed EDT):

- ``GroundConfig``, ``estimate_ground(points_odom, grid_spec, cfg) -> Grid2D`` ground height,
  ``estimate_ground_coarse(...) -> GroundEstimate`` (the coarse field, ``height_at(xy)``).
- ``signed_distance(occupied, resolution, observed=None) -> [rows, cols] float32``.
- ``LidarEsdfConfig``, ``LidarEsdfMapper(cfg, robot_height).integrate(points_lidar, T_odom_lidar,
  stamp_ns, point_times_ns=None, knot_times_ns=None, T_odom_lidar_knots=None)``, then
  ``.esdf()``, ``.ground()``, ``.obstacles()`` as ``Grid2D`` in ``odom``.
- ``deskew(points, point_times_ns, knot_times_ns, T_knots)``, ``knot_times(t0, t1, count)``.
"""

from splatblox_ros.core.esdf.deskew import deskew, knot_times
from splatblox_ros.core.esdf.distance import signed_distance
from splatblox_ros.core.esdf.ground import (
    GroundConfig,
    GroundEstimate,
    bilinear,
    estimate_ground,
    estimate_ground_coarse,
    slope_cone,
)
from splatblox_ros.core.esdf.mapper import IntegrationStats, LidarEsdfConfig, LidarEsdfMapper

__all__ = [
    "GroundConfig",
    "GroundEstimate",
    "IntegrationStats",
    "LidarEsdfConfig",
    "LidarEsdfMapper",
    "bilinear",
    "deskew",
    "estimate_ground",
    "estimate_ground_coarse",
    "knot_times",
    "signed_distance",
    "slope_cone",
]
