"""PathAlignCritic: mean distance of rollout points to the guide path.

Skipped near the goal and when the path ahead is blocked (more than ``max_path_occupancy_ratio`` of
its points within ``local_path_length`` in collision), so the robot may leave a path that a new
obstacle crosses.
"""

from __future__ import annotations

import numpy as np

from splatblox_ros.core.costmap import INSCRIBED
from splatblox_ros.core.mppi.critics.base import Critic, CriticData, register


@register("path_align")
class PathAlignCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray | None:
        cfg = self.cfg
        if data.path is None or len(data.path) < 2 or data.dist_to_goal < cfg.threshold_to_consider:
            return None
        i0 = data.robot_path_index()
        n = max(int(cfg.local_path_length / data.path.spacing), 1)
        local = data.path.points[i0 : i0 + n]
        c, _ = data.costmap.pose_cost(local[:, 0], local[:, 1], np.zeros(len(local), np.float32))
        if np.mean(c >= INSCRIBED) > cfg.max_path_occupancy_ratio:
            return None
        s = cfg.trajectory_point_step
        d = data.path.distance(data.x[s - 1 :: s], data.y[s - 1 :: s])  # [T/s, B]
        return self.weighted(d.mean(axis=0))
