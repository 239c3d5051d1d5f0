"""A minimal closed loop without ROS: the controller drives an ideal kinematic robot on a fixed
costmap. For tests, tuning and quick benchmarks; the full simulator lives in ``splatblox_ros.sim``."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from splatblox_ros.core.mppi.controller import FollowerState, MppiController, RobotState
from splatblox_ros.core.units import NS


@dataclass
class LoopRecord:
    """What happened: poses [N+1, 3] (x, y, yaw), commands [N, 3], the state and info per step."""

    poses: list = field(default_factory=list)
    cmds: list = field(default_factory=list)
    states: list = field(default_factory=list)
    infos: list = field(default_factory=list)
    t_s: list = field(default_factory=list)

    @property
    def path_length(self) -> float:
        p = np.asarray(self.poses)[:, :2]
        return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0


def run_kinematic(
    ctrl: MppiController,
    start: RobotState,
    max_time_s: float,
    dt: float | None = None,
    stop_states=(FollowerState.REACHED, FollowerState.FAILED, FollowerState.IDLE),
    start_ns: int = 0,
    keep_infos: bool = False,
) -> LoopRecord:
    """Run ``ctrl`` on an ideal robot (it moves exactly as commanded) from ``start`` for at most
    ``max_time_s`` simulated seconds at ``dt`` (default: the controller's model_dt); the costmap is
    treated as static and fresh. Stops early in one of ``stop_states``."""
    dt = ctrl.cfg.model_dt if dt is None else dt
    rec = LoopRecord()
    state = RobotState(start.x, start.y, start.yaw, start.vx, start.vy, start.wz)
    now = start_ns
    rec.poses.append(state.pose)
    for _ in range(int(round(max_time_s / dt))):  # simulated time steps
        ctrl.refresh_costmap(now)
        cmd, info = ctrl.compute(RobotState(state.x, state.y, state.yaw, state.vx, state.vy, state.wz, now), now)
        pose = ctrl.model.step(state.pose, cmd, dt)
        vy = cmd[1] if ctrl.model.holonomic else 0.0
        state = RobotState(pose[0], pose[1], pose[2], cmd[0], vy, cmd[2])
        now += int(round(dt * NS))
        rec.poses.append(state.pose)
        rec.cmds.append(np.asarray(cmd))
        rec.states.append(info.state)
        rec.t_s.append((now - start_ns) / NS)
        if keep_infos:
            rec.infos.append(info)
        if info.state in stop_states:
            break
    return rec


