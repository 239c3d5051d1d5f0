"""GoalCritic: mean distance of the rollout to the final goal, near the goal."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.mppi.critics.base import Critic, CriticConfig, CriticData, register_critic


@dataclass(frozen=True)
class GoalCriticConfig(CriticConfig):
    """Mean distance of a rollout to the goal, within ``threshold_to_consider`` [m] of it (Nav2 GoalCritic)."""

    cost_weight: float = 5.0
    cost_power: int = 1
    threshold_to_consider: float = 1.4  # [m]

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("threshold_to_consider", self.threshold_to_consider, 0.0)


@register_critic("goal", GoalCriticConfig)
class GoalCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray | None:
        if not data.goal_is_final or data.dist_to_goal > self.cfg.threshold_to_consider:
            return None
        gx, gy = np.float32(data.goal[0]), np.float32(data.goal[1])
        d = np.hypot(data.x - gx, data.y - gy)  # [T, B]
        return self.weighted(d.mean(axis=0))
