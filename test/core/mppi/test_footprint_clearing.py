"""Footprint clearing (``CostmapView.cleared_under``, Nav2's ``footprint_clearing_enabled``): a
lethal speck under the robot's own footprint does not pin it, and nothing outside the footprint
is freed.

The S3 closed-loop freezes at the shrub opening's far side (2026-12-17) had this shape: one lethal
cell of the fused map under the footprint's rear corner, so every rollout's first points
"collided", MPPI returned about zero and the robot stood still for the 10 s freeze time.
"""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.costmap import INSCRIBED, LETHAL
from splatblox_ros.core.mppi import FollowerState, Goal, MppiConfig, MppiController, RobotState, replace_nested
from splatblox_ros.core.mppi.costmap_view import CostmapView
from splatblox_ros.core.mppi.loop import run_kinematic
from splatblox_ros.core.robot import load_robot
from test.core.mppi import scenes

GHOST = load_robot("ghost")  # footprint 0.85 x 0.54 m
CFG = replace_nested(MppiConfig(), batch_size=500)
START = RobotState(0.0, 0.0, 0.0)


def _map(wall_x: float | None = None):
    """A lethal speck under the rear left corner of the robot at START, and optionally a lethal
    wall across the whole map at x = ``wall_x``."""
    g = scenes.empty(size=(12.0, 6.0))
    X, Y = g.cell_centres()
    lethal = (np.abs(X + 0.36) < 0.03) & (np.abs(Y - 0.21) < 0.03)  # one cell, inside the footprint
    if wall_x is not None:
        lethal |= np.abs(X - wall_x) < 0.08
    return scenes.costmap_from_lethal(lethal, g, GHOST.inscribed_radius)


def _view(grid) -> CostmapView:
    return CostmapView(grid, GHOST.footprint_polygon(), CFG.cost.unknown_cost, CFG.cost.footprint_yaw_bins)


def test_only_cells_under_the_footprint_are_lowered_and_only_when_the_pose_collides():
    grid = _map(wall_x=1.0)
    view = _view(grid)
    assert view.in_collision(0.0, 0.0, 0.0)[0]
    cleared, n = view.cleared_under(0.0, 0.0, 0.0)
    rr, cc = view.footprint_cells(0.0, 0.0, 0.0)
    under = np.zeros(grid.shape, bool)
    under[rr, cc] = True
    changed = cleared.grid.data != grid.data
    assert n == changed.sum() > 0 and not (changed & ~under).any()  # nothing outside the footprint
    assert (cleared.grid.data[changed] == INSCRIBED - 1).all() and (grid.data[changed] >= INSCRIBED).all()
    assert not cleared.in_collision(0.0, 0.0, 0.0)[0]
    X, _ = grid.cell_centres()
    assert (cleared.grid.data[np.abs(X - 1.0) < 0.08] == LETHAL).all()  # the wall stays
    # a pose not in collision: the same view, nothing cleared
    same, n0 = view.cleared_under(-3.0, 0.0, 0.0)
    assert same is view and n0 == 0


@pytest.mark.slow
def test_a_lethal_speck_under_the_footprint_does_not_pin_the_robot():
    c = MppiController(CFG, GHOST)
    c.set_costmap(_map(), 0)
    c.set_goal(Goal(4.0, 0.0))
    rec = run_kinematic(c, START, 8.0, keep_infos=True)
    assert rec.infos[0].footprint_cleared > 0 and "cells under the footprint cleared" in rec.infos[0].reason
    assert rec.infos[0].reason.startswith("following")
    assert rec.poses[-1][0] > 2.0 and c.state == FollowerState.FOLLOWING, rec.infos[-1].reason  # on its way (3 m in 8 s here)
    assert all(i.footprint_cleared == 0 for i in rec.infos[20:])  # once off the speck, the map is used as it is


@pytest.mark.slow
def test_without_clearing_the_same_speck_pins_it(monkeypatch):
    """The mechanism is what moves the robot: with cleared_under a no-op, the same start stays put."""
    monkeypatch.setattr(CostmapView, "cleared_under", lambda self, x, y, yaw: (self, 0))
    c = MppiController(CFG, GHOST)
    c.set_costmap(_map(), 0)
    c.set_goal(Goal(4.0, 0.0))
    rec = run_kinematic(c, START, 3.0, keep_infos=True)
    assert np.hypot(*rec.poses[-1][:2]) < 0.1 and rec.infos[-1].reason == "all rollouts collide"


@pytest.mark.slow
def test_the_robot_still_stops_before_a_wall_once_it_left_the_speck():
    """What the clearing could trade away: the wall 1 m ahead (the goal behind it) is never touched."""
    grid = _map(wall_x=1.2)
    c = MppiController(CFG, GHOST)
    c.set_costmap(grid, 0)
    c.set_goal(Goal(3.0, 0.0))
    rec = run_kinematic(c, START, 8.0)
    view = _view(grid)
    poses = np.array(rec.poses)
    X, _ = grid.cell_centres()
    wall = np.zeros(grid.shape, bool)
    wall[np.abs(X - 1.2) < 0.08] = True
    for x, y, yaw in poses:
        rr, cc = view.footprint_cells(x, y, yaw)
        assert not wall[rr, cc].any(), (x, y, yaw)
    assert poses[:, 0].max() > 0.2  # it did leave the start
