"""FrontRegion: the robot-frame rectangle shared by the mapper and the fusion node."""

from __future__ import annotations

import numpy as np
import pytest

from splatblox_ros.core.transforms import pose2d
from splatblox_ros.core.traversability import FrontRegion


def test_contains_in_robot_frame_at_identity():
    r = FrontRegion(width=8.0, depth=4.0)
    T = np.eye(4)
    pts = np.array([[0.1, 0.0], [3.9, 3.9], [3.9, -3.9], [-0.1, 0.0], [4.1, 0.0], [2.0, 4.1], [2.0, -4.1]])
    assert r.contains(pts, T).tolist() == [True, True, True, False, False, False, False]


@pytest.mark.parametrize("yaw", [0.3, np.pi / 2, -2.5, np.pi])
def test_contains_rotates_with_heading(yaw):
    r = FrontRegion(width=2.0, depth=3.0)
    T = pose2d(5.0, -2.0, yaw, z=0.7)
    ahead = np.array([5.0, -2.0]) + 1.5 * np.array([np.cos(yaw), np.sin(yaw)])
    behind = np.array([5.0, -2.0]) - 1.5 * np.array([np.cos(yaw), np.sin(yaw)])
    left_far = ahead + 1.5 * np.array([-np.sin(yaw), np.cos(yaw)])
    left_near = ahead + 0.9 * np.array([-np.sin(yaw), np.cos(yaw)])
    assert r.contains(np.stack([ahead, behind, left_far, left_near]), T).tolist() == [True, False, False, True]


def test_corners_and_bounding_grid_cover_region_on_lattice():
    r = FrontRegion(width=8.0, depth=4.0)
    T = pose2d(1.234, -0.77, 0.6)
    res = 0.05
    g = r.bounding_grid(T, res)
    # On the global lattice: centres at (k + 0.5) * res.
    assert np.allclose((np.array(g.origin) / res - 0.5) % 1.0, 0.0, atol=1e-6) or np.allclose(
        (np.array(g.origin) / res - 0.5) % 1.0, 1.0, atol=1e-6)
    # Every point of F falls inside the grid.
    rng = np.random.default_rng(0)
    local = np.stack([rng.uniform(0, 4, 5000), rng.uniform(-4, 4, 5000)], axis=1)
    c, s = np.cos(0.6), np.sin(0.6)
    odom = local @ np.array([[c, -s], [s, c]]).T + np.array([1.234, -0.77])
    assert r.contains(odom, T).all()
    _, _, inside = g.index_of(odom)
    assert inside.all()
    # The mask's area matches the rectangle's (8 m x 4 m) to within a cell row around the border.
    mask = r.grid_mask(g, T)
    area = mask.sum() * res * res
    assert abs(area - 32.0) < (2 * (8 + 4)) * res


@pytest.mark.parametrize("field,value", [("width", 0.0), ("depth", -1.0), ("width", float("nan")), ("depth", 1000.0)])
def test_invalid_region_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        FrontRegion(**{field: value})


def test_malformed_pose_is_rejected():
    with pytest.raises(ValueError, match="T_odom_base"):
        FrontRegion().contains(np.zeros((1, 2)), np.eye(3))
