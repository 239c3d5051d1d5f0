"""CostCritic: costmap cost along each rollout and footprint-aware collision.

Per scored point: collision when the centre cell is inscribed or lethal, or (``consider_footprint``)
a lethal cell lies under the footprint; "near collision" (``critical_cost`` per point) when the
footprint touches ``near_collision_cost``; otherwise the centre cost (0..252). A rollout costs
``(cost_weight * mean point cost) ** cost_power`` plus ``collision_cost`` if any point collides;
within ``near_goal_distance`` of the goal only collisions count.
"""

from __future__ import annotations

import numpy as np

from splatblox_ros.core.costmap import INSCRIBED, LETHAL
from splatblox_ros.core.mppi.critics.base import Critic, CriticData, register


@register("cost")
class CostCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray:
        cfg = self.cfg
        s = cfg.trajectory_point_step
        xs, ys = data.x[s - 1 :: s], data.y[s - 1 :: s]  # [T/s, B]
        view = data.costmap
        flat = view.flat_index(xs, ys)
        centre = view.centre_cost(flat)
        collide = centre >= INSCRIBED
        point = centre.astype(np.float32)
        if cfg.consider_footprint:
            fp = view.footprint_cost(flat, data.yaw[s - 1 :: s])
            collide |= fp >= LETHAL
            critical = (fp >= cfg.near_collision_cost) & ~collide
            point += critical * np.float32(cfg.critical_cost)
        collided = collide.any(axis=0)  # [B]
        data._cache["collided"] = collided
        if data.dist_to_goal < cfg.near_goal_distance:
            out = np.zeros(data.batch, np.float32)
        else:
            point[collide] = 0.0
            out = self.weighted(point.sum(axis=0) * np.float32(1.0 / (254.0 * data.x.shape[0])))
        out += collided * np.float32(cfg.collision_cost)
        return out
