"""Closed loops in the simulator (``splatblox_ros.sim.World``: rigid objects stop the robot) with a
geometric perception pipeline: every 0.5 s the follower gets the robot-centred 20 m window of the
world's Nav2 costmap, cells hidden behind obstacles unknown (``scenes.observed_window``), as the
fused costmap would give with perfect semantics."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.costmap import LETHAL
from splatblox_ros.core.mppi import FollowerState, Goal, MppiConfig, MppiController, RobotState, replace_nested
from splatblox_ros.core.mppi.path import resample_path
from splatblox_ros.core.robot import load_robot
from test.core.mppi import scenes

GHOST = load_robot("ghost")
JACKAL = load_robot("jackal")


def _drive(world, costs, ctrl, goal, max_s, dt=0.1, costmap=scenes.observed_window, on_plan=None):
    """Run the follower in ``world`` until reached, failed or ``max_s`` simulated seconds; a new
    local costmap (``costmap(costs, xy, k)``) every 0.5 s. Returns poses [N, 2], commands [N, 3], collisions."""
    now, collisions, poses, cmds = 0, 0, [], []
    every = int(round(0.5 / dt))
    for k in range(int(max_s / dt)):  # simulated time steps
        s = world.state
        if k % every == 0:
            ctrl.set_costmap(costmap(costs, (s.x, s.y), k // every), now)
            if k == 0:
                ctrl.set_goal(Goal(*goal))
        cmd, info = ctrl.compute(RobotState(s.x, s.y, s.yaw, s.vx, s.vy, s.wz, now), now)
        if on_plan is not None:
            on_plan(s, ctrl.plan)
        collisions += world.step(cmd, dt).collided
        poses.append((s.x, s.y))
        cmds.append(cmd)
        now += int(dt * 1e9)
        if info.state in (FollowerState.REACHED, FollowerState.FAILED):
            break
    return np.array(poses), np.array(cmds), collisions


# A hedge 30 m wide (arena fence to fence, y in [-15, 15]) at x = 8 whose only opening is at its
# +y end (y in [12.5, 15]); the goal 40 m behind it. The robot starts in front of the hedge's middle:
# the 20 m local costmap never shows the opening and the goal together.
HEDGE = [("dense_bush", (8.0, -1.25), (0.5, 13.75))]
HEDGE_BOUNDS = (-4.0, 52.0, -15.0, 15.0)
HEDGE_START, HEDGE_GOAL = (0.0, -4.0, 0.0), (48.0, 0.0)


@pytest.mark.slow
@pytest.mark.parametrize("enabled", [True, False], ids=["global_costmap", "local_only"])
def test_a_hedge_wider_than_the_local_costmap_is_passed_through_its_far_opening(enabled):
    world = scenes.box_world(HEDGE, HEDGE_BOUNDS, GHOST, HEDGE_START)
    costs = scenes.world_costmap(world, GHOST)
    # gamma 0: cruise at about 0.94 m/s instead of 0.6 (docs/mppi.md), which halves the 70 m drive
    cfg = replace_nested(MppiConfig(robot="ghost"), batch_size=300, gamma=0.0, global_costmap__enabled=enabled)
    ctrl = MppiController(cfg, GHOST)
    poses, _, collisions = _drive(world, costs, ctrl, HEDGE_GOAL, 200.0, costmap=lambda c, xy, k: scenes.observed_window(c, xy))
    events = [(e.kind, e.detail) for e in ctrl.events]
    assert collisions == 0
    if not enabled:  # the plan ends in front of the hedge: frozen, recovered, failed
        assert ctrl.state == FollowerState.FAILED, events
        assert poses[:, 0].max() < 8.0
        return
    assert ctrl.state == FollowerState.REACHED, events
    assert np.hypot(*(poses[-1] - HEDGE_GOAL)) < 0.5
    assert poses[:, 1].max() > 12.5  # through the opening (the only way)
    # The global map still holds the hedge (40 m behind the robot, far outside its last local
    # window): lethal where it stands, the opening free, the never-seen corner unknown.
    g = ctrl.global_costmap
    ys = np.arange(-12.0, 12.0, 0.5)
    front = np.stack([g.sample(np.stack([np.full_like(ys, x), ys], 1)) for x in (7.5, 7.6, 7.7)])  # its visible face
    assert np.mean((front == LETHAL).any(axis=0)) > 0.9, front
    assert g.sample(np.array([[8.0, 13.75]]))[0] < 253
    assert np.hypot(*(poses[-1] - (8.0, 0.0))) > 30.0


# The S1 seed 3 Jackal situation, as a twin: a bush row 6 m ahead (|y| < 4.2) with a 1.8 m passage
# full of low shrubs, and a detour round either end of the row, of nearly the same cost. The
# shrubs' cost flickers from one costmap to the next (as segmentation does), so which route is
# cheapest flips with every costmap.
TWIN = [("dense_bush", (6.0, -2.55), (0.45, 1.65)), ("dense_bush", (6.0, 2.55), (0.45, 1.65))]
TWIN_GOAL = (12.0, 0.5)


def _twin_costmap(costs, shrub, xy, k):
    g = costs.copy()
    g.data[shrub] = np.maximum(g.data[shrub], 150 if k % 2 else 100)
    return scenes.observed_window(g, xy, occlude=False)  # the bush row is low: the detour is seen


def _in_place_reversals(cmds) -> int:
    """Times the robot reversed its turn while standing (|vx| < 0.1 m/s, |wz| > 0.15 rad/s)."""
    turning = cmds[(np.abs(cmds[:, 0]) < 0.1) & (np.abs(cmds[:, 2]) > 0.15), 2]
    return int(np.sum(np.sign(turning[1:]) != np.sign(turning[:-1])))


@pytest.mark.slow
@pytest.mark.parametrize("ratio", [0.8, 1.0], ids=["hysteresis", "none"])
def test_two_near_equal_routes_give_at_most_one_switch_and_no_turning_in_place(ratio):
    world = scenes.box_world(TWIN, (-3.0, 15.0, -7.5, 7.5), JACKAL, (0.0, 0.0, 0.0))
    costs = scenes.world_costmap(world, JACKAL)
    X, Y = costs.cell_centres()
    shrub = (np.abs(X - 6.0) < 1.2) & (np.abs(Y) < 0.9)
    ctrl = MppiController(replace_nested(MppiConfig(robot="jackal"), batch_size=300, planner__switch_ratio=ratio), JACKAL)
    route = []  # which way the guide path crosses the row while the robot is in front of it

    def classify(s, plan):
        if plan is not None and s.x < 4.5:
            d = resample_path(plan.path, 0.1)
            near = np.abs(d[:, 0] - 6.0) < 0.3
            route.append(bool(near.any() and np.abs(d[near, 1]).max() < 1.0))

    poses, cmds, collisions = _drive(world, costs, ctrl, TWIN_GOAL, 60.0, dt=0.05,
                                     costmap=lambda c, xy, k: _twin_costmap(c, shrub, xy, k), on_plan=classify)
    flips = int(np.sum(np.diff(np.array(route, int)) != 0))
    if ratio == 1.0:  # the twin is a real near-tie: without hysteresis the guide path flips over and over
        assert flips >= 10, flips
        return
    assert ctrl.state == FollowerState.REACHED, [(e.kind, e.detail) for e in ctrl.events]
    assert collisions == 0
    assert flips <= 1 and ctrl.route_switches <= 1, (flips, ctrl.route_switches)
    assert _in_place_reversals(cmds) <= 1
    assert len(poses) * 0.05 < 30.0  # arrived without dithering (about 19 s; a straight drive takes 17 s)
