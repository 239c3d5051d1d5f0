"""Gaussian splat core (issue #5): a traversability-cost Gaussian map, ROS-free (numpy + torch).

Public API (stable; the gsplat mapper node and the cost-volume ESDF consume it):

- ``GSplatConfig``: every parameter, with units.
- ``GaussianMapper(cfg)``: ``integrate(points_odom, stamp_ns, cost_image, camera, T_odom_cam) ->
  IntegrateStats``, ``optimise(budget_s) -> OptimiseStats``, ``sample_points(sample_fraction) ->
  (xyz [M, 3], cost [M], opacity [M])`` (float32 numpy, odom frame), ``render(camera, T_odom_cam)``,
  ``view_loss(cost_image, camera, T_odom_cam)``.
- ``rasterize`` (fast) and ``rasterize_reference`` (slow dense twin) with ``RasterSettings`` and
  ``RenderOutput``.
"""

from .config import GSplatConfig
from .loss import cost_loss, ssim_map
from .mapper import GaussianMapper, IntegrateStats, OptimiseStats
from .rasterize import RasterSettings, RenderOutput, rasterize, rasterize_reference

__all__ = [
    "GSplatConfig",
    "GaussianMapper",
    "IntegrateStats",
    "OptimiseStats",
    "RasterSettings",
    "RenderOutput",
    "cost_loss",
    "rasterize",
    "rasterize_reference",
    "ssim_map",
]
