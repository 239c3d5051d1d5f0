"""PreferForwardCritic: integral of reverse speed, away from the goal."""

from __future__ import annotations

import numpy as np

from splatblox_ros.core.mppi.critics.base import Critic, CriticData, register


@register("prefer_forward")
class PreferForwardCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray | None:
        if data.dist_to_goal < self.cfg.threshold_to_consider:
            return None
        back = np.maximum(-data.v[0], 0).sum(axis=0) * np.float32(data.model_dt)
        return self.weighted(back)
