"""GoalAngleCritic: mean heading error to the final goal's yaw, close to the goal."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.mppi.critics.base import Critic, CriticConfig, CriticData, register_critic, wrap_angle


@dataclass(frozen=True)
class GoalAngleCriticConfig(CriticConfig):
    """Mean heading error to the goal's yaw, within ``threshold_to_consider`` [m] (Nav2 GoalAngleCritic)."""

    cost_weight: float = 3.0
    cost_power: int = 1
    threshold_to_consider: float = 0.5  # [m]

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("threshold_to_consider", self.threshold_to_consider, 0.0)


@register_critic("goal_angle", GoalAngleCriticConfig)
class GoalAngleCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray | None:
        gyaw = data.goal[2]
        if not data.goal_is_final or np.isnan(gyaw) or data.dist_to_goal > self.cfg.threshold_to_consider:
            return None
        err = np.abs(wrap_angle(data.yaw - np.float32(gyaw)))
        return self.weighted(err.mean(axis=0))
