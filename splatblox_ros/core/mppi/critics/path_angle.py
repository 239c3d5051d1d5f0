"""PathAngleCritic: heading of each rollout's end toward a path point ahead, applied while the
robot faces away from it by more than ``max_angle_to_furthest``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.mppi.critics.base import Critic, CriticConfig, CriticData, register_critic, wrap_angle


@dataclass(frozen=True)
class PathAngleCriticConfig(CriticConfig):
    """Heading of a rollout's end relative to a path point ahead (Nav2 PathAngleCritic).

    Attributes:
        offset_from_furthest: [path points] past the furthest reached.
        threshold_to_consider: [m] not applied within this distance to the goal.
        max_angle_to_furthest: [rad] applied only when the robot's heading error exceeds it.
        mode: 0 forward preference, 1 no direction preference (either end may lead).
    """

    cost_weight: float = 2.0
    cost_power: int = 1
    offset_from_furthest: int = 4
    threshold_to_consider: float = 0.5
    max_angle_to_furthest: float = 1.0
    mode: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("offset_from_furthest", self.offset_from_furthest, 0)
        check_range("threshold_to_consider", self.threshold_to_consider, 0.0)
        check_range("max_angle_to_furthest", self.max_angle_to_furthest, 0.0, 3.1416)
        check_range("mode", self.mode, 0, 1)


@register_critic("path_angle", PathAngleCriticConfig)
class PathAngleCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray | None:
        cfg = self.cfg
        if data.path is None or len(data.path) < 2 or data.dist_to_goal < cfg.threshold_to_consider:
            return None
        i = min(data.furthest_reached() + cfg.offset_from_furthest, len(data.path) - 1)
        tx, ty = (float(v) for v in data.path.points[i])
        rx, ry, ryaw = data.robot
        a = abs(float(wrap_angle(np.float32(np.arctan2(ty - ry, tx - rx) - ryaw))))
        if cfg.mode == 1:
            a = min(a, np.pi - a)
        if a < cfg.max_angle_to_furthest:
            return None
        ang = np.abs(wrap_angle(np.arctan2(np.float32(ty) - data.y[-1], np.float32(tx) - data.x[-1]) - data.yaw[-1]))
        if cfg.mode == 1:
            ang = np.minimum(ang, np.float32(np.pi) - ang)
        return self.weighted(ang)
