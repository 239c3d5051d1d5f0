"""PathFollowCritic: pulls rollout ends to a path point ahead of the furthest one reached."""

from __future__ import annotations

import numpy as np

from splatblox_ros.core.mppi.critics.base import Critic, CriticData, register


@register("path_follow")
class PathFollowCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray | None:
        cfg = self.cfg
        if data.path is None or len(data.path) < 2 or data.dist_to_goal < cfg.threshold_to_consider:
            return None
        i = min(data.furthest_reached() + cfg.offset_from_furthest, len(data.path) - 1)
        tx, ty = data.path.points[i]
        d = np.hypot(data.x[-1] - tx, data.y[-1] - ty)  # [B]
        return self.weighted(d)
