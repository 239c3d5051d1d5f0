"""TwirlingCritic: mean |wz| (keeps omnidirectional robots from spinning while they translate)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.mppi.critics.base import Critic, CriticConfig, CriticData, register_critic


@dataclass(frozen=True)
class TwirlingCriticConfig(CriticConfig):
    """Penalises mean |wz| (omnidirectional robots; Nav2 TwirlingCritic)."""

    cost_weight: float = 10.0
    cost_power: int = 1


@register_critic("twirling", TwirlingCriticConfig)
class TwirlingCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray | None:
        if data.goal_is_final and data.dist_to_goal < data.goal_tolerance:
            return None
        return self.weighted(np.abs(data.v[2]).mean(axis=0))
