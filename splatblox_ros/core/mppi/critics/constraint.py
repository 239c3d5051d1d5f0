"""ConstraintCritic: integral of the velocity beyond the robot's limits."""

from __future__ import annotations

import numpy as np

from splatblox_ros.core.mppi.critics.base import Critic, CriticData, register


@register("constraint")
class ConstraintCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray:
        m = data.model
        over = np.maximum(data.v[0] - m.v_max[0], 0) + np.maximum(m.v_min[0] - data.v[0], 0)  # [T, B]
        if m.holonomic:
            over += np.maximum(np.abs(data.v[1]) - m.v_max[1], 0)
        return self.weighted(over.sum(axis=0) * np.float32(data.model_dt))
