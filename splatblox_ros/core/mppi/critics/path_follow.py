"""PathFollowCritic: pulls rollout ends to a path point ahead of the furthest one reached."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.mppi.critics.base import Critic, CriticConfig, CriticData, register_critic


@dataclass(frozen=True)
class PathFollowCriticConfig(CriticConfig):
    """Distance of a rollout's end to the path point ``offset_from_furthest`` past the furthest one
    reached (Nav2 PathFollowCritic); not applied within ``threshold_to_consider`` [m] of the goal."""

    cost_weight: float = 5.0
    cost_power: int = 1
    offset_from_furthest: int = 5  # [path points, spaced one costmap cell]
    threshold_to_consider: float = 1.4  # [m]

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("offset_from_furthest", self.offset_from_furthest, 0)
        check_range("threshold_to_consider", self.threshold_to_consider, 0.0)


@register_critic("path_follow", PathFollowCriticConfig)
class PathFollowCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray | None:
        cfg = self.cfg
        if data.path is None or len(data.path) < 2 or data.dist_to_goal < cfg.threshold_to_consider:
            return None
        i = min(data.furthest_reached() + cfg.offset_from_furthest, len(data.path) - 1)
        tx, ty = data.path.points[i]
        d = np.hypot(data.x[-1] - tx, data.y[-1] - ty)  # [B]
        return self.weighted(d)
