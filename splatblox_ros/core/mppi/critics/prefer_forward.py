"""PreferForwardCritic: integral of reverse speed, away from the goal."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.mppi.critics.base import Critic, CriticConfig, CriticData, register_critic


@dataclass(frozen=True)
class PreferForwardCriticConfig(CriticConfig):
    """Penalises reverse motion (integral of max(-vx, 0) dt) away from the goal (Nav2 PreferForwardCritic)."""

    cost_weight: float = 5.0
    cost_power: int = 1
    threshold_to_consider: float = 0.5  # [m]

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("threshold_to_consider", self.threshold_to_consider, 0.0)


@register_critic("prefer_forward", PreferForwardCriticConfig)
class PreferForwardCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray | None:
        if data.dist_to_goal < self.cfg.threshold_to_consider:
            return None
        back = np.maximum(-data.v[0], 0).sum(axis=0) * np.float32(data.model_dt)
        return self.weighted(back)
