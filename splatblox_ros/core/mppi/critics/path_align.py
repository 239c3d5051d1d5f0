"""PathAlignCritic: mean distance of rollout points to the guide path.

Skipped near the goal and when the path ahead is blocked (more than ``max_path_occupancy_ratio`` of
its points within ``local_path_length`` in collision), so the robot may leave a path that a new
obstacle crosses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.costmap import INSCRIBED
from splatblox_ros.core.mppi.critics.base import Critic, CriticConfig, CriticData, register_critic


@dataclass(frozen=True)
class PathAlignCriticConfig(CriticConfig):
    """Mean distance of rollout points to the guide path (Nav2 PathAlignCritic).

    Attributes:
        max_path_occupancy_ratio: skip the critic when more than this fraction of the local path
            is in collision (the path is blocked: let the robot leave it).
        trajectory_point_step: score every n-th point.
        threshold_to_consider: [m] not applied within this distance to the goal.
        local_path_length: [m] length of the path ahead of the robot checked for occupancy.
    """

    cost_weight: float = 14.0
    cost_power: int = 1
    max_path_occupancy_ratio: float = 0.05
    trajectory_point_step: int = 4
    threshold_to_consider: float = 0.5
    local_path_length: float = 3.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("max_path_occupancy_ratio", self.max_path_occupancy_ratio, 0.0, 1.0)
        check_range("trajectory_point_step", self.trajectory_point_step, 1, 56)
        check_range("threshold_to_consider", self.threshold_to_consider, 0.0)
        check_range("local_path_length", self.local_path_length, 0.0, lo_open=True)


@register_critic("path_align", PathAlignCriticConfig)
class PathAlignCritic(Critic):
    def score(self, data: CriticData) -> np.ndarray | None:
        cfg = self.cfg
        if data.path is None or len(data.path) < 2 or data.dist_to_goal < cfg.threshold_to_consider:
            return None
        i0 = data.robot_path_index()
        n = max(int(cfg.local_path_length / data.path.spacing), 1)
        local = data.path.points[i0 : i0 + n]
        c, _ = data.costmap.pose_cost(local[:, 0], local[:, 1], np.zeros(len(local), np.float32))
        if np.mean(c >= INSCRIBED) > cfg.max_path_occupancy_ratio:
            return None
        s = cfg.trajectory_point_step
        d = data.path.distance(data.x[s - 1 :: s], data.y[s - 1 :: s])  # [T/s, B]
        return self.weighted(d.mean(axis=0))
