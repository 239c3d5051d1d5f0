"""The ``gsplat`` cost-volume backend: a thin adapter over the Gaussian splat core (issue #5)."""

from __future__ import annotations

import numpy as np

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.gsplat import GaussianMapper, GSplatConfig, OptimiseStats


def _numpy(x) -> np.ndarray:
    """Tensor or array -> numpy float32 on the host."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float32)


class GSplatVolume:
    """:class:`~splatblox_ros.core.traversability.volume.CostVolume` over ``GaussianMapper``."""

    def __init__(self, cfg: GSplatConfig | None = None) -> None:
        self.cfg = cfg or GSplatConfig()
        self.mapper = GaussianMapper(self.cfg)
        self.last_optimise: OptimiseStats | None = None  # what the latest optimise() did (stop reason, windows)

    @property
    def size(self) -> int:
        return len(self.mapper)

    def integrate(self, points_odom: np.ndarray, stamp_ns: int, cost_image: np.ndarray, camera: CameraModel,
                  T_odom_cam: np.ndarray, weight_image: np.ndarray | None = None) -> None:
        self.mapper.integrate(np.asarray(points_odom, dtype=np.float32), int(stamp_ns), cost_image, camera, T_odom_cam,
                              weight_image=weight_image)

    def optimise(self, budget_s: float | None = None) -> int:
        self.last_optimise = self.mapper.optimise(budget_s)
        return int(self.last_optimise)  # OptimiseStats: int() is the iterations run

    def sample_points(self, sample_fraction: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The Gaussians' sampled points (``GaussianMapper.sample_points``); the points of unnamed Gaussians
        (``GaussianMapper.unnamed``) carry a NaN cost: no evidence, so the cost volume ignores them."""
        xyz, cost, opacity = self.mapper.sample_points(sample_fraction)
        cost = _numpy(cost).reshape(-1)
        unnamed = self.mapper.unnamed().cpu().numpy()
        if unnamed.any():  # the samples are Gaussian-major, the same number per Gaussian
            cost = np.where(np.repeat(unnamed, len(cost) // len(unnamed)), np.float32(np.nan), cost)
        return _numpy(xyz).reshape(-1, 3), cost, _numpy(opacity).reshape(-1)

    def positions(self) -> np.ndarray:
        return _numpy(self.mapper.map.anchors)  # spawn positions: the LiDAR's, not the optimised means

    def render_cost(self, camera: CameraModel, T_odom_cam: np.ndarray) -> np.ndarray | None:
        return _numpy(self.mapper.render_cost(camera, T_odom_cam))
