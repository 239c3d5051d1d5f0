"""GoalCritic: mean distance of the rollout to the final goal, near the goal."""

from __future__ import annotations

import numpy as np

from splatblox_ros.core.mppi.critics.base import Critic, CriticData, register


@register("goal")
class GoalCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray | None:
        if not data.goal_is_final or data.dist_to_goal > self.cfg.threshold_to_consider:
            return None
        gx, gy = np.float32(data.goal[0]), np.float32(data.goal[1])
        d = np.hypot(data.x - gx, data.y - gy)  # [T, B]
        return self.weighted(d.mean(axis=0))
