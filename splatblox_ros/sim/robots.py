"""Robot kinematics for the simulator: velocity commands with velocity and acceleration limits.

``omni`` robots (Ghost) follow (vx, vy, wz); ``diff_drive`` robots (Jackal) ignore vy. Velocities
are in the body frame (base_link: x forward, y left), metres per second and radians per second.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from splatblox_ros.core.robot import RobotConfig, RobotState


def clip_command(robot: RobotConfig, cmd) -> np.ndarray:
    """Command (vx, vy, wz) clipped to the robot's velocity limits (vy = 0 for diff drive)."""
    vx, vy, wz = (float(c) for c in cmd)
    lim = robot.limits
    if not np.all(np.isfinite([vx, vy, wz])):
        return np.zeros(3)
    vy_max = 0.0 if robot.motion_model == "diff_drive" else lim.vy_max
    return np.array([np.clip(vx, lim.vx_min, lim.vx_max), np.clip(vy, -vy_max, vy_max), np.clip(wz, -lim.wz_max, lim.wz_max)])


def advance(robot: RobotConfig, state: RobotState, cmd, dt: float) -> RobotState:
    """The state after ``dt`` seconds of tracking ``cmd`` (vx, vy, wz) under the robot's limits:
    velocities move towards the clipped command at most at the acceleration limits, then the pose
    integrates the mean velocity over the step along the mid-step heading."""
    target = clip_command(robot, cmd)
    lim = robot.limits
    v0 = np.array(state.twist)
    amax = np.array([lim.ax_max, lim.ay_max, lim.az_max]) * dt
    v1 = v0 + np.clip(target - v0, -amax, amax)
    if robot.motion_model == "diff_drive":
        v1[1] = 0.0
    vm = 0.5 * (v0 + v1)
    yaw_mid = state.yaw + 0.5 * vm[2] * dt
    c, s = np.cos(yaw_mid), np.sin(yaw_mid)
    x = state.x + (c * vm[0] - s * vm[1]) * dt
    y = state.y + (s * vm[0] + c * vm[1]) * dt
    yaw = float(np.arctan2(np.sin(state.yaw + vm[2] * dt), np.cos(state.yaw + vm[2] * dt)))
    return replace(state, x=float(x), y=float(y), yaw=yaw, vx=float(v1[0]), vy=float(v1[1]), wz=float(v1[2]))


def footprint_samples(robot: RobotConfig, spacing: float = 0.02) -> np.ndarray:
    """Points [K, 2] in base_link covering the footprint rectangle: its boundary every ``spacing``
    metres and its interior on a grid of 2.5 x ``spacing``."""
    hl, hw = robot.length / 2, robot.width / 2
    nx = max(2, int(np.ceil(robot.length / spacing)) + 1)
    ny = max(2, int(np.ceil(robot.width / spacing)) + 1)
    xs, ys = np.linspace(-hl, hl, nx), np.linspace(-hw, hw, ny)
    edges = np.concatenate([
        np.stack([xs, np.full_like(xs, hw)], 1), np.stack([xs, np.full_like(xs, -hw)], 1),
        np.stack([np.full_like(ys, hl), ys], 1), np.stack([np.full_like(ys, -hl), ys], 1),
    ])
    gx, gy = np.meshgrid(np.linspace(-hl, hl, max(2, nx // 3)), np.linspace(-hw, hw, max(2, ny // 3)))
    return np.concatenate([edges, np.stack([gx.ravel(), gy.ravel()], 1)])
