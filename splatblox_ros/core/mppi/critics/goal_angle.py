"""GoalAngleCritic: mean heading error to the final goal's yaw, close to the goal."""

from __future__ import annotations

import numpy as np

from splatblox_ros.core.mppi.critics.base import Critic, CriticData, register, wrap_angle


@register("goal_angle")
class GoalAngleCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray | None:
        gyaw = data.goal[2]
        if not data.goal_is_final or np.isnan(gyaw) or data.dist_to_goal > self.cfg.threshold_to_consider:
            return None
        err = np.abs(wrap_angle(data.yaw - np.float32(gyaw)))
        return self.weighted(err.mean(axis=0))
