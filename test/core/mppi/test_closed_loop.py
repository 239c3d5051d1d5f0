"""Closed-loop behaviour of MppiController on synthetic costmaps with an ideal kinematic robot.

A smaller batch than the default (500 x 56) keeps each run to a few seconds on a shared CPU; the
optimizer is the same code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from splatblox_ros.core.costmap import LETHAL
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi import (
    FollowerState,
    Goal,
    GoalRejected,
    MppiConfig,
    MppiController,
    RobotState,
    replace_nested,
)
from splatblox_ros.core.mppi.loop import run_kinematic
from splatblox_ros.core.robot import load_robot
from test.core.mppi import scenes

JACKAL = load_robot("jackal")
GHOST = load_robot("ghost")
CFG = replace_nested(MppiConfig(), batch_size=500)


def _ctrl(grid, robot=JACKAL, cfg=CFG) -> MppiController:
    c = MppiController(cfg, robot)
    c.set_costmap(grid, 0)
    return c


@pytest.mark.slow
@pytest.mark.parametrize("robot", [JACKAL, GHOST], ids=["jackal", "ghost"])
def test_empty_map_reaches_goal_with_a_near_straight_path(robot):
    c = _ctrl(scenes.empty(), robot)
    c.set_goal(Goal(8.0, 1.0))
    rec = run_kinematic(c, RobotState(-8.0, 0.0, 0.2), 60.0)
    assert c.state == FollowerState.REACHED
    end = rec.poses[-1]
    assert math.hypot(end[0] - 8.0, end[1] - 1.0) <= CFG.xy_goal_tolerance
    straight = math.hypot(16.0, 1.0)
    assert rec.path_length <= 1.05 * straight


@pytest.mark.slow
def test_jackal_passes_a_1_2_m_corridor_without_touching_lethal():
    g = scenes.corridor(1.2, JACKAL.inscribed_radius)
    c = _ctrl(g)
    c.set_goal(Goal(4.0, -0.3))
    rec = run_kinematic(c, RobotState(-4.0, 0.6, 0.0), 60.0)
    assert c.state == FollowerState.REACHED
    poses = np.array(rec.poses)
    assert poses[:, 0].min() < -2.5 and poses[:, 0].max() > 2.5  # went through
    hits = scenes.touches_lethal(g, JACKAL.footprint_polygon(), poses)
    assert not hits.any(), f"footprint touched lethal at {poses[hits][:3]}"
    assert (g.data == LETHAL).sum() > 1000  # the walls are really there


@pytest.mark.slow
def test_waypoints_are_visited_in_order():
    c = _ctrl(scenes.empty())
    wps = [Goal(-4.0, 2.0), Goal(0.0, -2.0), Goal(4.0, 2.0, 0.0)]
    c.set_waypoints(wps)
    rec = run_kinematic(c, RobotState(-8.0, 0.0, 0.0), 90.0, keep_infos=True)
    assert c.state == FollowerState.REACHED
    kinds = [(e.kind, e.detail) for e in c.events if e.kind in ("waypoint_reached", "reached")]
    assert kinds == [("waypoint_reached", "waypoint 0"), ("waypoint_reached", "waypoint 1"), ("reached", "goal (4.00, 2.00)")]
    poses = np.array(rec.poses)
    # each waypoint was approached within its tolerance, in order
    first = [int(np.argmax(np.hypot(poses[:, 0] - w.x, poses[:, 1] - w.y) < CFG.waypoint_tolerance + 1e-6)) for w in wps]
    assert first[0] < first[1] < first[2]
    assert abs(poses[-1, 2]) <= CFG.yaw_goal_tolerance + 1e-6  # final heading enforced


@pytest.mark.slow
def test_unreachable_goal_freezes_after_10_s_recovers_then_fails():
    cfg = replace_nested(CFG, freeze__max_recoveries=1)
    c = _ctrl(scenes.boxed_goal(goal=(3.0, 0.0)), cfg=cfg)
    c.set_goal(Goal(3.0, 0.0))
    rec = run_kinematic(c, RobotState(-4.0, 0.0, 0.0), 90.0, keep_infos=True)
    assert c.state == FollowerState.FAILED
    kinds = [e.kind for e in c.events]
    assert kinds == ["goal", "freeze", "recovery_done", "freeze", "failed"]
    assert FollowerState.RECOVERING in rec.states
    # The first freeze comes once the remaining distance has not shrunk by min_progress for 10 s:
    # never earlier, and at most a few seconds later (progress is counted in min_progress steps).
    t = np.array(rec.t_s)
    poses = np.array(rec.poses[1:])
    t_freeze = c.events[1].stamp_ns / 1e9
    rem = np.array([i.remaining for i in rec.infos])
    at = int(np.searchsorted(t, t_freeze - 1e-9))
    t_last_progress = t[: at + 1][rem[: at + 1] > rem[at] + cfg.freeze.min_progress].max()
    assert 10.0 <= t_freeze - t_last_progress <= 13.0
    before = int(np.searchsorted(t, t_freeze - 10.0))
    assert rem[before] - rem[at] < cfg.freeze.min_progress
    assert np.hypot(poses[-1, 0] - 3.0, poses[-1, 1]) > 0.9  # never got inside the box


def test_goal_in_a_lethal_cell_is_rejected_and_a_new_goal_preempts():
    g = scenes.corridor(1.2, JACKAL.inscribed_radius)
    c = _ctrl(g)
    with pytest.raises(GoalRejected, match="lethal"):
        c.set_goal(Goal(0.0, 2.0))
    assert c.state == FollowerState.IDLE
    c.set_goal(Goal(4.0, 0.0))
    c.compute(RobotState(-4.0, 0.0, 0.0, stamp_ns=0), 0)
    c.set_goal(Goal(-5.0, 3.0))
    cmd, info = c.compute(RobotState(-4.0, 0.0, 0.0, stamp_ns=0), 0)
    assert info.state == FollowerState.FOLLOWING
    assert np.allclose(info.plan[-1], [-5.0, 3.0])


def test_stale_costmap_or_odometry_gives_zero_command_and_says_why():
    c = _ctrl(scenes.empty())
    c.set_goal(Goal(5.0, 0.0))
    st = RobotState(0.0, 0.0, 0.0, 0.5, 0.0, 0.0, stamp_ns=0)
    cmd, info = c.compute(st, 0)
    assert cmd[0] > 0  # moving while inputs are fresh (robot already at 0.5 m/s)
    cmd, info = c.compute(RobotState(0.0, 0.0, 0.0, 0.5, 0.0, 0.0, stamp_ns=int(1.9e9)), int(2e9))
    assert not cmd.any() and "costmap stale" in info.reason
    c.refresh_costmap(int(2e9))
    cmd, info = c.compute(RobotState(0.0, 0.0, 0.0, 0.5, 0.0, 0.0, stamp_ns=int(1.0e9)), int(2e9))
    assert not cmd.any() and "odometry stale" in info.reason
    cmd, info = c.compute(RobotState(0.0, 0.0, 0.0, 0.5, 0.0, 0.0, stamp_ns=int(2.0e9)), int(2.05e9))
    assert cmd[0] > 0 and info.reason == "following"


def test_no_goal_is_idle_with_zero_command():
    c = _ctrl(scenes.empty())
    cmd, info = c.compute(RobotState(0.0, 0.0, 0.0), 0)
    assert info.state == FollowerState.IDLE and not cmd.any()


@pytest.mark.slow
@pytest.mark.parametrize("global_costmap", [False, True], ids=["local_only", "global_costmap"])
def test_goal_beyond_a_robot_centred_costmap_is_reached_through_a_moving_window(global_costmap):
    """The paper's long missions: a 10 m local costmap that follows the robot, goal 24 m away.
    Without the global costmap the plan ends at the window's border toward the goal; with it the
    plan reaches the goal (through unknown space)."""

    world = Grid2D.centred((12.0, 0.0), 40.0, 12.0, 0.05, fill=0, dtype=np.uint8)
    X, Y = world.cell_centres()
    lethal = np.zeros(world.shape, bool)
    for cx, cy in ((6.0, 0.2), (12.0, -0.5), (18.0, 0.6)):  # obstacles on the straight line
        lethal |= np.hypot(X - cx, Y - cy) < 0.5
    world = scenes.costmap_from_lethal(lethal, world, JACKAL.inscribed_radius)
    c = MppiController(replace_nested(CFG, global_costmap__enabled=global_costmap), JACKAL)
    state = RobotState(0.0, 0.0, 0.0)
    goal = Goal(24.0, 0.0)
    now, dt, plans_short = 0, 0.05, 0
    for k in range(int(80 / dt)):  # simulated time steps
        if k % 10 == 0:  # a new local costmap every 0.5 s, centred on the robot
            local = Grid2D.centred((state.x, state.y), 10.0, 10.0, 0.05, fill=0, dtype=np.uint8)
            lx, ly = local.cell_centres()
            local.data[:] = world.sample(np.stack([lx.ravel(), ly.ravel()], 1), fill=255).reshape(local.shape)
            c.set_costmap(local, now)
            if k == 0:
                c.set_goal(goal)
        cmd, info = c.compute(RobotState(state.x, state.y, state.yaw, state.vx, state.vy, state.wz, now), now)
        plans_short += c.plan is not None and not c.plan.reaches_goal
        pose = c.model.step(state.pose, cmd, dt)
        assert world.sample(pose[None, :2])[0] < 253, f"centre entered an obstacle at {pose}"
        state = RobotState(pose[0], pose[1], pose[2], cmd[0], 0.0, cmd[2])
        now += int(dt * 1e9)
        if info.state != FollowerState.FOLLOWING:
            break
    assert c.state == FollowerState.REACHED, [(e.kind, e.detail) for e in c.events]
    if global_costmap:
        assert plans_short == 0  # the global costmap holds the goal: every plan reaches it
    else:
        assert plans_short > 100  # most of the way the goal lay beyond the local costmap
