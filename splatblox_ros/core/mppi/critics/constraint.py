"""ConstraintCritic: integral of the velocity beyond the robot's limits."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.mppi.critics.base import Critic, CriticConfig, CriticData, register_critic


@dataclass(frozen=True)
class ConstraintCriticConfig(CriticConfig):
    """Penalises velocities outside the robot's limits (Nav2 ConstraintCritic)."""

    cost_weight: float = 4.0  # [-]
    cost_power: int = 1  # [-]


@register_critic("constraint", ConstraintCriticConfig)
class ConstraintCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray:
        m = data.model
        over = data.v[0] - m.v_max[0]  # [T, B]
        np.maximum(over, 0, out=over)
        under = m.v_min[0] - data.v[0]
        over += np.maximum(under, 0, out=under)
        if m.holonomic:
            side = np.abs(data.v[1])
            side -= m.v_max[1]
            over += np.maximum(side, 0, out=side)
        return self.weighted(over.sum(axis=0) * np.float32(data.model_dt))
