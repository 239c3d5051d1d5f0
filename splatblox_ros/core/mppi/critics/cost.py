"""CostCritic: costmap cost along each rollout and footprint-aware collision.

Per scored point: collision when the centre cell is inscribed or lethal, or (``consider_footprint``)
a lethal cell lies under the footprint; "near collision" (``critical_cost`` per point) when the
footprint touches ``near_collision_cost``; otherwise the centre cost (0..252). A rollout costs
``(cost_weight * mean point cost) ** cost_power`` plus ``collision_cost`` if any point collides;
within ``near_goal_distance`` of the goal only collisions count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.costmap import INSCRIBED, LETHAL
from splatblox_ros.core.mppi.critics.base import Critic, CriticConfig, CriticData, register_critic


@dataclass(frozen=True)
class CostCriticConfig(CriticConfig):
    """Costmap cost and footprint collision (Nav2 CostCritic).

    Attributes:
        cost_weight: weight of the point costs (normalised by 254, summed, divided by the rollout length).
        consider_footprint: check the robot's footprint (yaw-binned) for collision, not only its centre.
        collision_cost: added to a rollout that collides (any footprint cell lethal, centre inscribed).
        critical_cost: added per point whose footprint touches a cost >= ``near_collision_cost``.
        near_collision_cost: footprint cost [0, 253] from which a point is "near collision".
        near_goal_distance: [m] within this distance to the goal only collisions are scored.
        unknown_cost: cost [0, 254] given to unknown (255) cells and to points off the map;
            254 makes unknown space a collision.
        trajectory_point_step: score every n-th point of a rollout.
        footprint_yaw_bins: number of footprint orientations precomputed over [0, pi).
    """

    cost_weight: float = 3.81
    cost_power: int = 1
    consider_footprint: bool = True
    collision_cost: float = 1000000.0
    critical_cost: float = 300.0
    near_collision_cost: int = 253
    near_goal_distance: float = 0.5
    unknown_cost: int = 200
    trajectory_point_step: int = 2
    footprint_yaw_bins: int = 16

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("collision_cost", self.collision_cost, 0.0)
        check_range("critical_cost", self.critical_cost, 0.0)
        check_range("near_collision_cost", self.near_collision_cost, 0, 253)
        check_range("near_goal_distance", self.near_goal_distance, 0.0)
        check_range("unknown_cost", self.unknown_cost, 0, 254)
        check_range("trajectory_point_step", self.trajectory_point_step, 1, 56)
        check_range("footprint_yaw_bins", self.footprint_yaw_bins, 1, 180)


@register_critic("cost", CostCriticConfig)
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
