"""Freeze detection and recovery.

The paper calls a robot frozen when it is stuck, or oscillating, for more than 10 s while not at
the goal. Here: frozen when the remaining distance to the goal (along the guide path) has not
shrunk by ``min_progress`` for ``freeze_time_s``; "stuck" when the robot also stayed within
``stuck_radius`` of where it was when it last made progress, "oscillating" otherwise. The
recovery backs up (when the footprint behind is free) and then rotates toward the plan.
"""

from __future__ import annotations

import math

import numpy as np

from splatblox_ros.core.mppi.config import FreezeConfig
from splatblox_ros.core.mppi.costmap_view import CostmapView
from splatblox_ros.core.mppi.critics.base import wrap_angle
from splatblox_ros.core.units import NS


class FreezeDetector:
    """Tracks progress toward the goal; ``update`` returns "stuck" / "oscillating" once frozen."""

    def __init__(self, cfg: FreezeConfig) -> None:
        self.cfg = cfg
        self._best = math.inf
        self._t_best: int | None = None
        self._anchor = (0.0, 0.0)

    def reset(self, stamp_ns: int, xy, remaining: float = math.inf) -> None:
        self._best = remaining
        self._t_best = stamp_ns
        self._anchor = (float(xy[0]), float(xy[1]))

    def seconds_without_progress(self, stamp_ns: int) -> float:
        return 0.0 if self._t_best is None else (stamp_ns - self._t_best) / NS

    def update(self, stamp_ns: int, xy, remaining: float) -> str | None:
        """Feed the robot position and remaining distance [m]; returns the freeze reason or None."""
        if self._t_best is None or remaining <= self._best - self.cfg.min_progress or not math.isfinite(self._best):
            self.reset(stamp_ns, xy, remaining)
            return None
        if self.seconds_without_progress(stamp_ns) <= self.cfg.freeze_time_s:
            return None
        moved = math.hypot(xy[0] - self._anchor[0], xy[1] - self._anchor[1])
        return "stuck" if moved < self.cfg.stuck_radius else "oscillating"


class Recovery:
    """Back up, then rotate toward the plan. ``step`` returns the command, or None when done."""

    def __init__(self, cfg: FreezeConfig, wz_max: float) -> None:
        self.cfg = cfg
        self.wz_max = float(wz_max)
        self.phase = "done"
        self._t0 = 0
        self._start_xy = (0.0, 0.0)

    def start(self, stamp_ns: int, pose, costmap: CostmapView | None) -> None:
        self._t0 = stamp_ns
        self._start_xy = (float(pose[0]), float(pose[1]))
        self.phase = "backup" if self._backup_is_free(pose, costmap) else "rotate"

    def _backup_is_free(self, pose, costmap: CostmapView | None) -> bool:
        if costmap is None or self.cfg.backup_distance <= 0:
            return False
        s = np.linspace(0.05, self.cfg.backup_distance, 8)
        x = pose[0] - s * math.cos(pose[2])
        y = pose[1] - s * math.sin(pose[2])
        return not bool(costmap.in_collision(x, y, np.full_like(s, pose[2])).any())

    def step(self, stamp_ns: int, pose, target_heading: float | None, costmap: CostmapView | None, dt: float):
        """Command (vx, vy, wz) for this cycle, or None when the recovery has finished."""
        elapsed = (stamp_ns - self._t0) / NS
        if self.phase == "backup":
            moved = math.hypot(pose[0] - self._start_xy[0], pose[1] - self._start_xy[1])
            limit = min(self.cfg.recovery_timeout_s, 3.0 * self.cfg.backup_distance / self.cfg.backup_speed)
            if moved >= self.cfg.backup_distance or elapsed > limit:
                self.phase, self._t0 = "rotate", stamp_ns
                elapsed = 0.0
            else:
                return np.array([-self.cfg.backup_speed, 0.0, 0.0])
        if self.phase == "rotate":
            if target_heading is None or elapsed > self.cfg.recovery_timeout_s:
                self.phase = "done"
                return None
            err = float(wrap_angle(np.float32(target_heading - pose[2])))
            if abs(err) < self.cfg.rotate_tolerance:
                self.phase = "done"
                return None
            wz = math.copysign(min(max(1.5 * abs(err), 0.3), 0.6 * self.wz_max), err)
            if costmap is not None and bool(costmap.in_collision(pose[0], pose[1], pose[2] + wz * dt * 3)[0]):
                self.phase = "done"  # turning would hit something: give control back
                return None
            return np.array([0.0, 0.0, wz])
        return None
