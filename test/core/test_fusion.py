"""ESDF fusion core: GSplat inside the front region, LiDAR elsewhere, fallbacks, distances across F's edge."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt

from splatblox_ros.core.fusion import FusionConfig, fuse, resample
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.transforms import pose2d

RES = 0.05


def _lidar_with(obstacles_xy_r):
    g = Grid2D.centred((0.0, 0.0), 30.0, 30.0, RES)
    X, Y = g.cell_centres()
    occ = np.zeros(g.shape, bool)
    for x, y, r in obstacles_xy_r:
        occ |= (X - x) ** 2 + (Y - y) ** 2 <= r * r
    g.data[:] = np.where(occ, -distance_transform_edt(occ) * RES, distance_transform_edt(~occ) * RES)
    return g


def _gsplat_front(T, obstacles_xy_r, cfg):
    g = cfg.region.bounding_grid(T, RES)
    X, Y = g.cell_centres()
    occ = np.zeros(g.shape, bool)
    for x, y, r in obstacles_xy_r:
        occ |= (X - x) ** 2 + (Y - y) ** 2 <= r * r
    d = np.where(occ, 0.0, distance_transform_edt(~occ) * RES).astype(np.float32)
    d[~cfg.region.grid_mask(g, T)] = np.nan
    g.data[:] = d
    return g


def test_grass_in_front_is_cleared_and_tree_behind_is_kept():
    cfg = FusionConfig()
    T = pose2d(0.0, 0.0, 0.3)
    fwd = np.array([np.cos(0.3), np.sin(0.3)])
    grass = (*(2.0 * fwd), 0.5)  # LiDAR sees grass as an obstacle 2 m ahead
    tree_behind = (-3.0, 0.0, 0.3)
    trunk_ahead = (*(3.0 * fwd + np.array([-np.sin(0.3), np.cos(0.3)]) * 2.0), 0.2)
    lidar = _lidar_with([grass, tree_behind, trunk_ahead])
    gs = _gsplat_front(T, [trunk_ahead], cfg)  # camera: grass pliable, trunk rigid
    res = fuse(lidar, 10_000_000_000, gs, 9_800_000_000, T, cfg)
    assert res.gsplat_used and res.reason == ""
    s = lambda x, y: float(res.esdf.sample(np.array([[x, y]]))[0])  # noqa: E731
    assert s(*(2.0 * fwd)) > 0.2  # grass centre free in the fused ESDF
    assert s(-3.0, 0.0) <= 0  # tree behind, from the LiDAR
    assert s(*trunk_ahead[:2]) <= 0  # trunk ahead, from both
    assert float(lidar.sample(np.array([2.0 * fwd]))[0]) < 0  # ... where the LiDAR said obstacle


def test_distance_sees_obstacles_across_the_front_edge():
    cfg = FusionConfig(front_rear=0.0)  # the paper's region: F starts at base_link
    T = pose2d(0.0, 0.0, 0.0)
    behind = (-0.5, 0.0, 0.2)  # just behind F (x < 0): LiDAR only
    lidar = _lidar_with([behind])
    gs = _gsplat_front(T, [], cfg)  # GSplat: F all free (its own EDT knows nothing behind)
    res = fuse(lidar, 0, gs, 0, T, cfg)
    d = float(res.esdf.sample(np.array([[0.2, 0.0]]))[0])
    assert d == pytest.approx(0.5, abs=2 * RES)  # 0.7 m from the centre, minus the 0.2 m radius


def test_stale_or_missing_gsplat_falls_back_to_lidar_and_says_so():
    cfg = FusionConfig(max_gsplat_age=1.0)
    T = pose2d(0.0, 0.0, 0.0)
    lidar = _lidar_with([(2.0, 0.0, 0.5)])
    gs = _gsplat_front(T, [], cfg)
    old = fuse(lidar, 5_000_000_000, gs, 3_000_000_000, T, cfg)
    assert not old.gsplat_used and "old" in old.reason
    assert float(old.esdf.sample(np.array([[2.0, 0.0]]))[0]) <= 0
    none = fuse(lidar, 0, None, None, T, cfg)
    assert "no GSplat" in none.reason and float(none.esdf.sample(np.array([[2.0, 0.0]]))[0]) <= 0
    # LiDAR-only fusion reproduces the LiDAR ESDF (up to EDT boundary conventions)
    ref = resample(lidar, none.esdf)
    ok = np.isfinite(ref)
    assert np.nanmax(np.abs(none.esdf.data[ok] - ref[ok])) <= RES + 1e-6


def test_unknown_gsplat_cells_use_lidar():
    cfg = FusionConfig()
    T = pose2d(0.0, 0.0, 0.0)
    lidar = _lidar_with([(2.0, 1.0, 0.3)])
    gs = _gsplat_front(T, [], cfg)
    X, Y = gs.cell_centres()
    gs.data[(X > 1.5) & (X < 2.5) & (Y > 0.5)] = np.nan  # not seen by the camera
    res = fuse(lidar, 0, gs, 0, T, cfg)
    assert float(res.esdf.sample(np.array([[2.0, 1.0]]))[0]) <= 0
    assert float(res.esdf.sample(np.array([[2.0, -2.0]]))[0]) > 0


def test_config_validation_names_fields():
    with pytest.raises(ValueError, match="window_size"):
        FusionConfig(window_size=0.0)
    with pytest.raises(ValueError, match="depth"):
        FusionConfig(front_depth=-1.0)


def test_a_rear_extension_keeps_the_gsplat_decision_under_the_footprint():
    T = pose2d(0.0, 0.0, 0.0)
    grass_under_robot = (-0.3, 0.0, 0.4)  # LiDAR: the grass the robot stands in is an obstacle
    lidar = _lidar_with([grass_under_robot])
    paper = FusionConfig(front_rear=0.0)
    extended = FusionConfig(front_rear=0.6)
    for cfg, free in ((paper, False), (extended, True)):
        gs = _gsplat_front(T, [], cfg)
        res = fuse(lidar, 0, gs, 0, T, cfg)
        assert (float(res.esdf.sample(np.array([[-0.3, 0.0]]))[0]) > 0) == free
    with pytest.raises(ValueError, match="rear"):
        FusionConfig(front_rear=-1.0)


def test_a_gsplat_esdf_from_the_future_is_stale():
    # issue #20: after a bag loop (clock back) the GSplat ESDF of the previous loop has a negative age;
    # it was fused as fresh for over 60 s. Beyond max_gsplat_lead it is stale; a small lead is not.
    cfg = FusionConfig(max_gsplat_age=1.5, max_gsplat_lead=0.5)
    T = pose2d(0.0, 0.0, 0.0)
    lidar = _lidar_with([(2.0, 0.0, 0.5)])  # LiDAR: grass ahead is an obstacle
    gs = _gsplat_front(T, [], cfg)  # GSplat: all free in front
    s = lambda res: float(res.esdf.sample(np.array([[2.0, 0.0]]))[0])  # noqa: E731
    future = fuse(lidar, 5_000_000_000, gs, 8_100_000_000, T, cfg)  # 3.1 s "from the future"
    assert not future.gsplat_used and "newer than the LiDAR ESDF" in future.reason and "clock jump" in future.reason
    assert s(future) <= 0  # LiDAR decides: the old loop's free grass is not reused
    lead = fuse(lidar, 5_000_000_000, gs, 5_300_000_000, T, cfg)  # 0.3 s lead: within tolerance
    assert lead.gsplat_used and lead.reason == "" and s(lead) > 0
    edge = fuse(lidar, 5_000_000_000, gs, 5_600_000_000, T, cfg)
    assert not edge.gsplat_used
    with pytest.raises(ValueError, match="max_gsplat_lead"):
        FusionConfig(max_gsplat_lead=-0.1)


def test_a_window_that_would_cut_the_front_region_is_refused_naming_both_sizes():
    # issue #19: a 12 m deep front region in the 20 m robot-centred window lost everything beyond 10 m
    with pytest.raises(ValueError, match=r"window_size must cover the front region: 20.0 m < 2 x 12.0 m"):
        FusionConfig(window_size=20.0, front_depth=12.0)
    with pytest.raises(ValueError, match="front_width 30.0 m"):
        FusionConfig(window_size=20.0, front_width=30.0)
    assert FusionConfig(window_size=24.0, front_depth=12.0).front_depth == 12.0
