"""PathAngleCritic: heading of each rollout's end toward a path point ahead, applied while the
robot faces away from it by more than ``max_angle_to_furthest``."""

from __future__ import annotations

import numpy as np

from splatblox_ros.core.mppi.critics.base import Critic, CriticData, register, wrap_angle


@register("path_angle")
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
