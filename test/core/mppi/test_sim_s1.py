"""Closed loop in the simulator's S1 scene (bush row with an overgrown passage and a tree) on the
ground-truth costmap: the follower reaches the goal without touching a rigid object."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt

from splatblox_ros.core.costmap import InflationConfig, costs_from_distance
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi import FollowerState, Goal, MppiConfig, MppiController, RobotState, replace_nested
from splatblox_ros.core.robot import load_robot
from splatblox_ros.sim.scenarios import make_scenario
from splatblox_ros.sim.world import RIGID


def ground_truth_costmap(scenario, robot, resolution=0.05) -> Grid2D:
    """Nav2 costs: rigid objects lethal and inflated (0.8 m), pliable vegetation and ground classes
    as semantic cost (as the fused costmap would give with perfect perception)."""
    trav = scenario.world.traversability_grid(resolution)
    sem = scenario.world.cost_grid(resolution)
    rigid = trav.data == RIGID
    d = np.where(rigid, 0.0, distance_transform_edt(~rigid) * resolution).astype(np.float32)
    costs = costs_from_distance(d, InflationConfig(0.8, robot.inscribed_radius, 3.0), semantic=sem.data)
    return Grid2D(costs, trav.origin, trav.resolution)


@pytest.mark.slow
@pytest.mark.parametrize(("robot_name", "seed"), [("ghost", 0), ("ghost", 3), ("jackal", 1)])
def test_s1_reaches_goal_without_rigid_collision(robot_name, seed):
    robot = load_robot(robot_name)
    sc = make_scenario("S1", seed, robot)
    ctrl = MppiController(replace_nested(MppiConfig(robot=robot_name), batch_size=500), robot)
    ctrl.set_costmap(ground_truth_costmap(sc, robot), 0)
    ctrl.set_goal(Goal(*sc.goal))
    dt, now, collisions, touched = 0.05, 0, 0, set()
    for _ in range(int(90 / dt)):  # simulated seconds
        s = sc.world.state
        ctrl.refresh_costmap(now)
        cmd, info = ctrl.compute(RobotState(s.x, s.y, s.yaw, s.vx, s.vy, s.wz, now), now)
        step = sc.world.step(cmd, dt)
        collisions += step.collided
        touched.update(step.classes)
        now += int(dt * 1e9)
        if info.state in (FollowerState.REACHED, FollowerState.FAILED):
            break
    assert ctrl.state == FollowerState.REACHED, [(e.kind, e.detail) for e in ctrl.events]
    assert collisions == 0, f"touched rigid {sorted(touched)}"
    s = sc.world.state
    assert np.hypot(s.x - sc.goal[0], s.y - sc.goal[1]) <= ctrl.cfg.xy_goal_tolerance + 1e-6
