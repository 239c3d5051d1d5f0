"""The trial judge for a stream of true poses: the benchmark's rules (``TrialConfig``, ``FreezeMonitor``)
in ``splatblox-navbench --ros``'s order, for any caller that receives the poses as they come
(``splatblox-launch``'s mission: ``tools/mission.py``).
"""

from __future__ import annotations

import numpy as np

from splatblox_ros.core.units import NS
from splatblox_ros.navbench.config import TrialConfig
from splatblox_ros.navbench.metrics import FreezeMonitor


class TrialJudge:
    """The benchmark's rules applied to a stream of true poses, as they arrive (ROS-free).

    ``update`` takes the newest poses (sim time [ns], x, y, yaw), the sim's collision count and the follower's
    state line; it returns ``(outcome, detail)`` once the mission has ended, else None. Order, as in
    ``splatblox-navbench --ros``: collision, reached (within ``goal_tolerance``), the follower gave
    up (frozen), stuck or oscillating (``FreezeMonitor``: frozen), over the time limit (timeout).
    """

    def __init__(self, start_xy, goal_xy, trial: TrialConfig) -> None:
        self.trial = trial
        self.goal = np.asarray(goal_xy, np.float64)[:2]
        self.start = np.asarray(start_xy, np.float64)[:2]
        self.straight = float(np.hypot(*(self.goal - self.start)))
        self.limit_ns = int(trial.time_limit(self.straight) * NS)
        self.freeze = FreezeMonitor(trial.freeze_time_s, trial.stuck_radius, trial.oscillation_ratio)
        self.t0_ns: int | None = None
        self.t_ns = 0  # [ns] since the first pose
        self.length = 0.0
        self.prev = self.start.copy()
        self.trajectory: list[tuple[float, float, float]] = []  # (t [s], x, y)

    @property
    def d_goal(self) -> float:
        return float(np.hypot(*(self.goal - self.prev)))

    def update(self, poses, collisions: int, follower_state: str, estimate_xy=None) -> tuple[str, str] | None:
        """``estimate_xy``: the robot's odometry position, when known: the goal then counts as reached
        where the odometry places the robot (as ``splatblox-navbench`` judges it); else the true pose."""
        if not poses:
            return None
        why = ""
        for stamp, x, y, yaw in poses:
            if self.t0_ns is None:
                self.t0_ns = stamp
            xy = np.array([x, y], np.float64)
            self.length += float(np.hypot(*(xy - self.prev)))
            self.prev, self.t_ns = xy, stamp - self.t0_ns
            self.trajectory.append((self.t_ns / NS, x, y))
            why = why or self.freeze.update(stamp, x, y, yaw)
        px, py = self.prev
        if collisions > 0:
            return "collision", f"the sim counted a rigid contact near ({px:.2f}, {py:.2f})"
        d = self.d_goal if estimate_xy is None else float(np.hypot(*(self.goal - np.asarray(estimate_xy, np.float64)[:2])))
        if d < self.trial.goal_tolerance:
            return "reached", ""
        if follower_state.startswith("failed"):
            return "frozen", f"follower: {follower_state}"
        if why:
            return "frozen", why
        if self.t_ns > self.limit_ns:
            return "timeout", f"time limit {self.limit_ns / NS:.0f} s"
        return None

    def speed(self, window_s: float = 1.0) -> float:
        """[m/s] mean speed over the last ``window_s`` of simulated time (0 before two poses)."""
        if len(self.trajectory) < 2:
            return 0.0
        tr = np.asarray(self.trajectory[-200:])
        recent = tr[tr[:, 0] >= tr[-1, 0] - window_s]
        if len(recent) < 2 or recent[-1, 0] <= recent[0, 0]:
            return 0.0
        return float(np.hypot(*np.diff(recent[:, 1:], axis=0).T).sum() / (recent[-1, 0] - recent[0, 0]))
