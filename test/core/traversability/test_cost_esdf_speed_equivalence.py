"""The cost ESDF's speed-ups give the outputs of the code they replaced.

The references below are copies of the implementation before each speed-up (kept here only);
inputs are seeded random scenes (ground, shrubs and grass with unseen interiors, trunks, posts
hidden in grass, a LiDAR-like scan of them) that the code under test did not make.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from splatblox_ros.core import fusion
from splatblox_ros.core.esdf.distance import signed_distance
from splatblox_ros.core.fusion import FusionResult, gsplat_stale_reason, resample
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.traversability import FlatGround, TraversabilityConfig, cost_esdf
from splatblox_ros.core.traversability.cost_esdf import cost_volume_esdf, disk_maximum_filter
from splatblox_ros.core.traversability.region import FrontRegion


# ------------------------------------------------------------------------------------ references
def fill_vegetation_interior_reference(c_cell, scan, flat, height, point_cost, cfg, rigid_unseen=None):
    """``fill_vegetation_interior`` before the row-run disk filter (scipy's footprint filter)."""
    unknown = np.isnan(c_cell)
    if rigid_unseen is not None:
        unknown &= ~rigid_unseen
    if not unknown.any():
        return c_cell
    with np.errstate(invalid="ignore"):
        source = (c_cell >= cfg.pliable_min_cost) & (c_cell < cfg.lethal_threshold)
    if not source.any():
        return c_cell
    unknown = unknown | cost_esdf.ground_specks(c_cell, cfg)  # not part of the speed-up
    veg = (point_cost >= cfg.pliable_min_cost) & (point_cost < cfg.lethal_threshold)
    top = np.full(c_cell.size, cfg.raised_height, np.float32)
    np.maximum.at(top, flat[veg], height[veg].astype(np.float32))
    r = int(np.ceil(cfg.fill_unknown / cfg.resolution))
    disk = np.hypot(*np.mgrid[-r:r + 1, -r:r + 1]) <= r
    top = ndimage.maximum_filter(top.reshape(c_cell.shape), footprint=disk, mode="nearest")
    dist, (ri, ci) = ndimage.distance_transform_edt(unknown, return_indices=True)
    near = unknown & (dist * cfg.resolution <= cfg.fill_unknown + 1e-6) & source[ri, ci]
    if not near.any():
        return c_cell
    take = near
    if scan is not None:
        cells, h = scan
        in_band = np.isfinite(h) & (h <= cfg.height_max)
        scan_top = np.full(c_cell.size, -np.inf, np.float32)
        np.maximum.at(scan_top, cells[in_band], h[in_band].astype(np.float32))
        take = near & (scan_top.reshape(c_cell.shape) <= top[ri, ci] + cfg.fill_height_margin)
    take &= np.isnan(c_cell)
    out = c_cell.copy()
    out[take] = c_cell[ri[take], ci[take]]
    return out


# ---------------------------------------------------------------------------------------- inputs
def _disc(rng, cx, cy, radius, z0, z1, n, cost, opacity=0.9):
    a = rng.uniform(0, 2 * np.pi, n)
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    z = rng.uniform(z0, z1, n)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a), z], 1), np.full(n, cost), np.full(n, opacity)


def random_scene(seed: int):
    """(xyz, cost, opacity, scan, T_odom_base): ground, shrubs and grass patches seen only on their
    faces (interiors removed), trunks, and posts hidden in grass that only the scan sees."""
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(-np.pi, np.pi)
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:2, 3] = rng.uniform(-3, 3, 2)
    parts, scan, hidden = [], [], []
    n_ground = 60_000
    gx, gy = rng.uniform(-6, 6, n_ground) + T[0, 3], rng.uniform(-6, 6, n_ground) + T[1, 3]
    parts.append((np.stack([gx, gy, rng.normal(0, 0.01, n_ground)], 1), np.full(n_ground, rng.uniform(0.0, 0.3)),
                  np.full(n_ground, 0.9)))
    scan.append(parts[0][0][::5])
    for _ in range(rng.integers(3, 9)):  # vegetation: pliable, interior unseen
        cx, cy = T[:2, 3] + rng.uniform(-4, 4, 2)
        rad, top = rng.uniform(0.2, 1.2), rng.uniform(0.2, 1.2)
        xyz, c, o = _disc(rng, cx, cy, rad, 0.0, top, 8000, rng.choice([0.6, 0.75, 0.8]), rng.uniform(0.3, 1.0))
        inner = rng.uniform(0.4, 0.9) * rad
        keep = np.hypot(xyz[:, 0] - cx, xyz[:, 1] - cy) > inner
        parts.append((xyz[keep], c[keep], o[keep]))
        hidden.append((cx, cy, inner))
        scan.append(np.column_stack([xyz[:, :2], xyz[:, 2] * rng.uniform(0.5, 1.05)])[::4])  # returns inside too
    for _ in range(rng.integers(1, 5)):  # rigid trunks and rocks
        cx, cy = T[:2, 3] + rng.uniform(-4, 4, 2)
        xyz, c, o = _disc(rng, cx, cy, rng.uniform(0.05, 0.4), 0.0, rng.uniform(0.15, 1.5), 4000, 1.0, 0.95)
        parts.append((xyz, c, o))
        scan.append(xyz[::3])
    for _ in range(rng.integers(0, 4)):  # posts hidden inside vegetation: scan only
        cx, cy = T[:2, 3] + rng.uniform(-4, 4, 2)
        scan.append(_disc(rng, cx, cy, 0.05, 0.2, rng.uniform(0.3, 1.5), 300, 1.0)[0])
    xyz, cost, opacity = (np.concatenate([p[i] for p in parts]) for i in range(3))
    seen = np.ones(len(xyz), bool)  # the camera sees neither a shrub's inside nor the ground under it
    for cx, cy, inner in hidden:
        seen &= np.hypot(xyz[:, 0] - cx, xyz[:, 1] - cy) > inner
    xyz, cost, opacity = xyz[seen], cost[seen], opacity[seen]
    cost = cost.copy()
    cost[rng.random(len(cost)) < 0.001] = np.nan
    return (xyz.astype(np.float32), cost.astype(np.float32), opacity.astype(np.float32),
            np.concatenate(scan).astype(np.float32), T)


CONFIGS = [TraversabilityConfig(), TraversabilityConfig(fill_unknown=0.5, fill_height_margin=0.0, pliable_min_cost=0.5),
           TraversabilityConfig(resolution=0.1, fill_unknown=2.0, raised_height=0.0, front_rear=0.0),
           TraversabilityConfig(fill_unknown=1.0, lethal_min_height=0.0, fill_holes=0.0)]


# ---------------------------------------------------------------------------------------- tests
@pytest.mark.parametrize("shape,radius", [((181, 138), 20), ((5, 7), 20), ((1, 1), 3), ((60, 3), 4), ((50, 40), 0),
                                          ((33, 90), 1), ((97, 64), 10)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_disk_maximum_filter_equals_scipy_footprint_filter(shape, radius, dtype):
    rng = np.random.default_rng(radius * 1000 + shape[0])
    a = rng.random(shape).astype(dtype)
    a[rng.random(shape) < 0.6] = 0.2  # many ties, as the vegetation-top grid has
    a[rng.random(shape) < 0.05] = -np.inf
    disk = np.hypot(*np.mgrid[-radius:radius + 1, -radius:radius + 1]) <= radius
    ref = ndimage.maximum_filter(a, footprint=disk, mode="nearest")
    got = disk_maximum_filter(a, radius)
    assert got.dtype == ref.dtype and np.array_equal(got, ref)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("cfg_i", range(len(CONFIGS)))
@pytest.mark.parametrize("with_scan", [True, False])
def test_cost_volume_esdf_and_fill_equal_reference(seed, cfg_i, with_scan, monkeypatch):
    """Whole pipeline with the reference fill swapped in vs as shipped, and each fill call's result."""
    xyz, cost, opacity, scan, T = random_scene(seed)
    cfg = CONFIGS[cfg_i]
    scan_xyz = scan if with_scan else None
    calls = []
    new_fill = cost_esdf.fill_vegetation_interior

    def spy(*args):
        out = new_fill(*args)
        calls.append((args, out))
        return out

    monkeypatch.setattr(cost_esdf, "fill_vegetation_interior", spy)
    got = cost_volume_esdf(xyz, cost, opacity, T, FlatGround(0.0), cfg, scan_xyz=scan_xyz)
    monkeypatch.setattr(cost_esdf, "fill_vegetation_interior", fill_vegetation_interior_reference)
    ref = cost_volume_esdf(xyz, cost, opacity, T, FlatGround(0.0), cfg, scan_xyz=scan_xyz)
    assert np.array_equal(got.esdf.data, ref.esdf.data, equal_nan=True)
    assert np.array_equal(got.cost.data, ref.cost.data, equal_nan=True)
    assert np.array_equal(got.in_region, ref.in_region) and got.points_used == ref.points_used
    assert len(calls) == 1
    args, out = calls[0]
    exp = fill_vegetation_interior_reference(*args)
    assert out.dtype == exp.dtype and np.array_equal(out, exp, equal_nan=True)
    if cfg_i == 0:  # the scene exercises the fill: something unknown got a cost
        assert np.isnan(args[0]).sum() > np.isnan(out).sum()


# ------------------------------------------------------------------------ the front region's mask
@pytest.mark.parametrize("seed", range(6))
def test_front_region_grid_mask_equals_the_whole_grid_test(seed):
    """``FrontRegion.grid_mask`` (tested on F's bounding box only) equals ``contains`` on every cell
    centre of the grid, at random and axis-aligned headings (cells exactly on F's edges)."""

    rng = np.random.default_rng(seed)
    for k in range(12):
        yaw = rng.uniform(-np.pi, np.pi) if k % 2 else rng.integers(-4, 5) * np.pi / 2
        T = np.eye(4)
        T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        T[:2, 3] = rng.uniform(-50, 50, 2) if k % 3 else np.round(rng.uniform(-5, 5, 2), 1)
        res = float(rng.choice([0.05, 0.1, 0.04]))
        region = FrontRegion(float(rng.choice([8.0, 3.0, 0.5])), float(rng.choice([4.0, 2.0])), float(rng.choice([0.0, 1.0])))
        size = float(rng.choice([20.0, 9.0, 4.0]))  # 4 m: F runs off the window
        grid = Grid2D.centred(T[:2, 3] + rng.uniform(-1, 1, 2) * (k % 4 == 0), size, size, res)
        X, Y = grid.cell_centres()
        whole = region.contains(np.stack([X, Y], axis=-1), T)
        assert np.array_equal(region.grid_mask(grid, T), whole)
        if k == 0:
            assert whole.any()


def fuse_reference(lidar, lidar_stamp_ns, gsplat, gsplat_stamp_ns, T_odom_base, cfg):
    """``core.fusion.fuse`` before its speed-ups: F's mask tested on every cell of the window and
    the signed EDT of the whole window."""

    out = Grid2D.centred(T_odom_base[:2, 3], cfg.window_size, cfg.window_size, cfg.resolution, z=lidar.z)
    d_lidar = resample(lidar, out)
    X, Y = out.cell_centres()
    front = cfg.region.contains(np.stack([X, Y], axis=-1), T_odom_base)
    reason = gsplat_stale_reason(lidar_stamp_ns, gsplat is not None, gsplat_stamp_ns, cfg)
    d_gs = np.full(out.shape, np.nan, np.float32) if reason else resample(gsplat, out)
    use_gs = front & np.isfinite(d_gs)
    chosen = np.where(use_gs, d_gs, d_lidar)
    known = ~np.isnan(chosen)
    obstacles = known & (chosen <= 0.0)
    fused = signed_distance(obstacles, cfg.resolution)
    fused = np.where(use_gs, np.minimum(fused, d_gs), fused).astype(np.float32)
    fused[~known] = np.nan
    n_front = int(front.sum())
    cover = float(use_gs.sum()) / n_front if n_front else 0.0
    if not reason and cover < 0.5:
        reason = f"GSplat ESDF covers only {100 * cover:.0f}% of the front region; LiDAR used for the rest"
    return FusionResult(Grid2D(fused, out.origin, out.resolution, out.z), front, use_gs, gsplat_used=bool(use_gs.any()),
                        reason=reason, stats={"front_cells": n_front, "front_gsplat_fraction": cover})


def lidar_esdf(rng, centre, size=24.0, res=0.05, obstacle_frac=0.003, known="disc"):
    """A LiDAR ESDF slice: random obstacles, observed within a range (or everywhere / nowhere)."""

    g = Grid2D.centred(centre, size, size, res)
    X, Y = g.cell_centres()
    observed = {"disc": np.hypot(X - centre[0], Y - centre[1]) < rng.uniform(3.0, 12.0),
                "all": np.ones(g.shape, bool), "none": np.zeros(g.shape, bool),
                "patchy": rng.random(g.shape) < 0.9}[known]
    g.data[:] = signed_distance(rng.random(g.shape) < obstacle_frac, res, observed)
    return g


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5])
def test_fuse_equals_reference(seed):
    """``fuse`` vs the copy of the old code, on LiDAR ESDFs of random obstacles observed in a disc,
    everywhere, nowhere or in patches, with a GSplat ESDF from a random scene (fresh or stale)."""

    xyz, cost, opacity, scan, T = random_scene(seed)
    gs = cost_volume_esdf(xyz, cost, opacity, T, FlatGround(0.0), TraversabilityConfig(), scan_xyz=scan).esdf
    rng = np.random.default_rng(seed)
    cfg = fusion.FusionConfig()
    for known in ("disc", "all", "none", "patchy"):
        for frac in (0.003, 0.0, 0.3):
            lidar = lidar_esdf(rng, T[:2, 3] + rng.uniform(-2, 2, 2), obstacle_frac=frac, known=known)
            for gsplat, gst in ((gs, 10**9), (None, None), (gs, 10**8)):  # fresh, missing, stale
                got = fusion.fuse(lidar, 10**9, gsplat, gst, T, cfg)
                ref = fuse_reference(lidar, 10**9, gsplat, gst, T, cfg)
                assert got.esdf.data.dtype == ref.esdf.data.dtype == np.float32
                assert np.array_equal(got.esdf.data, ref.esdf.data, equal_nan=True), (known, frac, gst)
                assert got.esdf.origin == ref.esdf.origin and got.esdf.z == ref.esdf.z
                assert np.array_equal(got.front_mask, ref.front_mask) and np.array_equal(got.from_gsplat, ref.from_gsplat)
                assert (got.gsplat_used, got.reason, got.stats) == (ref.gsplat_used, ref.reason, ref.stats)
