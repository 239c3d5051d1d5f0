"""TwirlingCritic: mean |wz| (keeps omnidirectional robots from spinning while they translate)."""

from __future__ import annotations

import numpy as np

from splatblox_ros.core.mppi.critics.base import Critic, CriticData, register


@register("twirling")
class TwirlingCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray | None:
        if data.goal_is_final and data.dist_to_goal < data.goal_tolerance:
            return None
        return self.weighted(np.abs(data.v[2]).mean(axis=0))
