"""DWA baseline: drives to a goal in free space, avoids a wall in front, stops when boxed in."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.navbench.dwa import DwaConfig, DwaPlanner, laserscan_from_points


def _run(obstacles_xy, goal, steps=300, radius=0.3):
    cfg = DwaConfig()
    dwa = DwaPlanner(cfg, v_max=1.0, v_min=0.0, w_max=1.5, a_max=1.5, aw_max=3.0, collision_radius=radius)
    x = y = yaw = v = w = 0.0
    obs = np.asarray(obstacles_xy, float).reshape(-1, 2)
    min_clear = np.inf
    for _ in range(steps):
        c, s = np.cos(yaw), np.sin(yaw)
        rel = obs - [x, y]
        pb = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], np.full(len(obs), 0.5)], 1)
        ranges = laserscan_from_points(pb, np.full(len(obs), 0.5), cfg)
        g = np.array(goal) - [x, y]
        v, w, _ = dwa.compute(v, w, np.array([c * g[0] + s * g[1], -s * g[0] + c * g[1]]), ranges)
        yaw += w * cfg.control_period
        x += v * np.cos(yaw) * cfg.control_period
        y += v * np.sin(yaw) * cfg.control_period
        if len(obs):
            min_clear = min(min_clear, np.hypot(*(obs - [x, y]).T).min())
        if np.hypot(goal[0] - x, goal[1] - y) < 0.3:
            return True, min_clear
    return False, min_clear


def test_free_space_reaches_the_goal():
    ok, _ = _run(np.zeros((0, 2)), (5.0, 2.0))
    assert ok


def test_avoids_a_wall_in_the_way():
    wall = np.stack([np.full(40, 3.0), np.linspace(-1.0, 1.0, 40)], 1)
    ok, clear = _run(wall, (6.0, 0.0))
    assert ok and clear > 0.3


def test_boxed_in_it_does_not_collide():
    ang = np.linspace(-np.pi, np.pi, 200)
    ring = np.stack([1.2 * np.cos(ang), 1.2 * np.sin(ang)], 1)
    ok, clear = _run(ring, (5.0, 0.0), steps=100)
    assert not ok and clear > 0.3


def test_scan_uses_the_obstacle_band_only():
    cfg = DwaConfig()
    pts = np.array([[2.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 4.0, 0.0]])
    r = laserscan_from_points(pts, np.array([0.02, 0.5, 2.0]), cfg)  # ground, obstacle, overhang
    assert r.min() == pytest.approx(3.0) and (r < cfg.max_range).sum() == 1
    with pytest.raises(ValueError, match="band_max"):
        DwaConfig(band_min=1.0, band_max=0.5)
