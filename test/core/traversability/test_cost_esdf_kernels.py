"""The numba binning of ``cost_volume_esdf`` (core/traversability/kernels.py) gives every grid of
the numpy code it replaced, bit for bit.

The references below are copies of ``cost_volume_esdf`` and the helpers the kernels replaced, before
the kernels (kept here only). Inputs
the code did not make: GSplat samples of simulator S4 frames with the LiDAR ground estimate (NaN
where unknown), seeded random scenes, and random clouds with NaN, inf, out-of-range opacities and
costs, points outside the grid and empty clouds.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.traversability import FlatGround, TraversabilityConfig
from splatblox_ros.core.traversability import cost_esdf as ce
from splatblox_ros.core.traversability.cost_esdf import TraversabilityGrids, cost_volume_esdf
from splatblox_ros.core.traversability.ground import GridGround, GroundModel
from test.core.traversability.test_cost_esdf_speed_equivalence import CONFIGS, random_scene


# ------------------------------------------------------------------------------------ references
def supported_lethal_reference(flat: np.ndarray, height: np.ndarray, weighted_cost: np.ndarray, shape: tuple[int, int],
                     threshold: float, min_height: float, radius_cells: int) -> np.ndarray:
    """[M] bool: points to keep under the rule of ``TraversabilityConfig.lethal_min_height``.

    A point is dropped when its weighted cost is lethal, it lies at most ``min_height`` above the
    ground, and no lethal point higher than ``min_height`` falls in a cell within ``radius_cells``
    (Euclidean, centre to centre) of its own.

    Args:
        flat: [M] flat cell indices into a grid of ``shape``.
        height: [M] height above the local ground [m].
        weighted_cost: [M] opacity-weighted costs.
    """
    lethal = weighted_cost >= threshold
    low = lethal & (height <= min_height)
    if not low.any():
        return np.ones(len(flat), bool)
    raised = np.zeros(shape[0] * shape[1], bool)
    raised[flat[lethal & ~low]] = True
    raised = raised.reshape(shape)
    if not raised.any():
        return ~low
    if radius_cells > 0:
        near = ndimage.distance_transform_edt(~raised) <= radius_cells + 1e-6
    else:
        near = raised
    return ~low | near.ravel()[flat]


def unexplained_returns_unknown_reference(c_cell: np.ndarray, cells: np.ndarray, h: np.ndarray,
                                 flat: np.ndarray, height: np.ndarray, point_cost: np.ndarray,
                                 cfg: TraversabilityConfig) -> np.ndarray:
    """``c_cell`` with the non-lethal cells that hold a raised scan return but no raised pliable
    evidence set unknown (``TraversabilityConfig.raised_height``).

    Args:
        c_cell: [rows, cols] float32 cell costs (NaN unknown).
        cells, h: [K] the scan returns' flat cell indices and heights above the ground (:func:`_scan_heights`).
        flat, height, point_cost: [M] the counted volume points' cells, heights above ground and costs.
    """
    in_band = h <= cfg.height_max
    standing = np.zeros(c_cell.size, bool)
    standing[cells[(h > cfg.raised_height) & in_band]] = True
    raised = np.zeros(c_cell.size, bool)
    raised[cells[(h > cfg.lethal_min_height) & in_band]] = True
    pliable = np.zeros(c_cell.size, bool)
    pliable[flat[(height > cfg.raised_height) & (point_cost >= cfg.pliable_min_cost)]] = True
    with np.errstate(invalid="ignore"):
        lethal = c_cell >= cfg.lethal_threshold
    veto = ((standing & ~pliable).reshape(c_cell.shape) & ~lethal) | (lethal & ~raised.reshape(c_cell.shape))
    return np.where(veto, np.float32(np.nan), c_cell).astype(np.float32)


def scan_heights_reference(scan_xyz: np.ndarray, grid: Grid2D, ground_cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """([K] flat cell indices, [K] heights above the local ground [m]) of the scan returns inside the grid."""
    scan = np.asarray(scan_xyz, dtype=np.float32).reshape(-1, 3)
    idx, cells = bin_reference(scan, grid)
    return cells, scan[idx, 2] - ground_cells[cells]


def bin_reference(xyz: np.ndarray, grid: Grid2D) -> tuple[np.ndarray, np.ndarray]:
    """(indices into ``xyz`` [K] of the points inside the grid, their flat cell indices [K])."""
    res = grid.resolution
    x0, y0 = grid.origin[0] - 0.5 * res, grid.origin[1] - 0.5 * res
    colf = (xyz[:, 0] - np.float32(x0)) * np.float32(1.0 / res)
    rowf = (xyz[:, 1] - np.float32(y0)) * np.float32(1.0 / res)
    idx = np.flatnonzero((colf >= 0) & (colf < grid.cols) & (rowf >= 0) & (rowf < grid.rows))  # NaN compares False
    return idx, rowf[idx].astype(np.intp) * grid.cols + colf[idx].astype(np.intp)


def cost_volume_esdf_reference(xyz_odom: np.ndarray, cost: np.ndarray, opacity: np.ndarray, T_odom_base: np.ndarray,
                     ground: GroundModel, cfg: TraversabilityConfig,
                     scan_xyz: np.ndarray | None = None) -> TraversabilityGrids:
    """``cost_volume_esdf`` before the numba binning (numpy masks, np.maximum.at)."""
    xyz = np.asarray(xyz_odom, dtype=np.float32).reshape(-1, 3)
    cost = np.asarray(cost, dtype=np.float32).reshape(-1)
    opacity = np.asarray(opacity, dtype=np.float32).reshape(-1)
    if not (len(xyz) == len(cost) == len(opacity)):
        raise ValueError(f"xyz, cost and opacity must have the same length, got {len(xyz)}, {len(cost)}, {len(opacity)}")
    region = cfg.region
    grid = region.bounding_grid(T_odom_base, cfg.resolution)
    in_region = region.grid_mask(grid, T_odom_base)
    robot_xy = np.asarray(T_odom_base, dtype=np.float64)[:2, 3].reshape(1, 2)
    z_slice = float(ground.height_at(robot_xy)[0])
    if not np.isfinite(z_slice):  # no ground known under the robot: the slice at the base height
        z_slice = float(np.asarray(T_odom_base)[2, 3])

    # Bin in float32 with one combined mask and one compaction (the volume holds ~10^6 points).
    res = cfg.resolution
    x0, y0 = grid.origin[0] - 0.5 * res, grid.origin[1] - 0.5 * res
    colf = (xyz[:, 0] - np.float32(x0)) * np.float32(1.0 / res)
    rowf = (xyz[:, 1] - np.float32(y0)) * np.float32(1.0 / res)
    keep = (colf >= 0) & (colf < grid.cols) & (rowf >= 0) & (rowf < grid.rows)  # NaN compares False
    keep &= (opacity >= cfg.min_opacity) & np.isfinite(cost)
    idx = np.flatnonzero(keep)
    flat = rowf[idx].astype(np.intp) * grid.cols + colf[idx].astype(np.intp)
    # Ground once per cell (at its centre), not per point: a few thousand lookups instead of ~10^6.
    X, Y = grid.cell_centres()
    ground_cells = ground.height_at(np.stack([X.ravel(), Y.ravel()], axis=1)).astype(np.float32)
    h = xyz[idx, 2] - ground_cells[flat]
    band = (h >= cfg.height_min) & (h <= cfg.height_max)  # NaN ground or z drops the point
    flat, idx, h = flat[band], idx[band], h[band]
    w = ce.opacity_weight(np.clip(opacity[idx], 0.0, 1.0), cfg.full_opacity)
    wc = np.clip(cost[idx], 0.0, 1.0) * w
    if cfg.lethal_min_height > 0:
        ok = supported_lethal_reference(flat, h, wc, grid.shape, cfg.lethal_threshold, cfg.lethal_min_height,
                              int(round(cfg.lethal_support_radius / res)))
        flat, idx, wc, h = flat[ok], idx[ok], wc[ok], h[ok]
    c_cell = ce._cell_costs_flat(flat, wc, grid.shape)
    n_used = len(idx)
    c_cell = ce.fill_holes(c_cell, int(round(cfg.fill_holes / cfg.resolution)))
    scan = None if scan_xyz is None else scan_heights_reference(scan_xyz, grid, ground_cells)  # binned once for both rules
    rigid_unseen = None
    if scan is not None and cfg.raised_height > 0:  # before fill_unknown, whose own rule may give a vetoed cell a pliable neighbour's cost
        vetoed = unexplained_returns_unknown_reference(c_cell, *scan, flat, h, cost[idx], cfg)
        with np.errstate(invalid="ignore"):
            rigid_unseen = (c_cell >= cfg.lethal_threshold) & np.isnan(vetoed)
        c_cell = vetoed
    if cfg.fill_unknown > 0:  # into F only (the grid's corners outside F keep their own evidence)
        c_cell = np.where(in_region, ce.fill_vegetation_interior(c_cell, scan, flat, h, cost[idx], cfg, rigid_unseen), c_cell)
    c_cell = ce.drop_lethal_specks(c_cell, cfg.lethal_threshold, int(round(cfg.lethal_min_size / cfg.resolution)))
    lethal = c_cell >= cfg.lethal_threshold  # NaN compares False: unknown is never an obstacle
    d_geo = ce.signed_distance_to_lethal(lethal, cfg.resolution, cfg.edt_backend)
    with np.errstate(invalid="ignore"):
        d = np.minimum((1.0 - c_cell) * cfg.d_max, d_geo)
    d[~in_region] = np.nan
    c_out = c_cell.copy()
    c_out[~in_region] = np.nan
    return TraversabilityGrids(
        esdf=Grid2D(d.astype(np.float32), grid.origin, grid.resolution, z_slice),
        cost=Grid2D(c_out, grid.origin, grid.resolution, z_slice),
        in_region=in_region,
        points_used=n_used,
    )


# ---------------------------------------------------------------------------------------- checks
def assert_same(a: TraversabilityGrids, b: TraversabilityGrids) -> None:
    for name in ("esdf", "cost"):
        ga, gb = getattr(a, name), getattr(b, name)
        assert ga.data.dtype == gb.data.dtype and ga.data.shape == gb.data.shape
        assert np.array_equal(ga.data, gb.data, equal_nan=True), name
        assert ga.origin == gb.origin and ga.resolution == gb.resolution and ga.z == gb.z
    assert np.array_equal(a.in_region, b.in_region)
    assert a.points_used == b.points_used


def both(*args, **kw):
    assert_same(cost_volume_esdf(*args, **kw), cost_volume_esdf_reference(*args, **kw))


def _sloped_ground(T, rng, nan_share=0.1):
    """A tilted, bumpy ground lattice round the pose with some unknown (NaN) cells."""
    x0, y0 = T[0, 3] - 8, T[1, 3] - 8
    n = 33
    data = (0.05 * np.arange(n)[None, :] - 0.03 * np.arange(n)[:, None] + rng.normal(0, 0.02, (n, n))).astype(np.float32)
    data[rng.random((n, n)) < nan_share] = np.nan
    return GridGround(Grid2D(data, (x0, y0), 0.5))


# ----------------------------------------------------------------------------------------- tests
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("cfg_i", range(len(CONFIGS)))
def test_random_scenes_identical(seed, cfg_i):
    xyz, cost, opacity, scan, T = random_scene(seed)
    rng = np.random.default_rng(seed)
    ground = FlatGround(0.0) if seed % 2 else _sloped_ground(T, rng)
    both(xyz, cost, opacity, T, ground, CONFIGS[cfg_i], scan_xyz=scan if seed % 3 else None)


@pytest.mark.parametrize("seed", range(8))
def test_random_clouds_with_bad_values_identical(seed):
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(0, 40_000))
    T = np.eye(4)
    yaw = rng.uniform(-np.pi, np.pi)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:3, 3] = rng.uniform(-2, 2, 3)
    xyz = np.column_stack([rng.uniform(-7, 7, (n, 2)) + T[:2, 3], rng.uniform(-0.5, 2.0, n)]).astype(np.float32)
    cost = rng.choice([0.0, 0.3, 0.6, 0.75, 0.9, 1.0], n).astype(np.float32) + rng.normal(0, 0.05, n).astype(np.float32)
    opacity = rng.uniform(-0.2, 1.2, n).astype(np.float32)
    for arr in (xyz[:, 0], xyz[:, 1], xyz[:, 2], cost, opacity):  # NaN, inf
        arr[rng.random(n) < 0.01] = np.nan
        arr[rng.random(n) < 0.005] = np.inf
        arr[rng.random(n) < 0.005] = -np.inf
    scan = np.column_stack([rng.uniform(-7, 7, (n // 4, 2)) + T[:2, 3], rng.uniform(-0.3, 2.0, n // 4)]).astype(np.float32)
    scan[rng.random(len(scan)) < 0.02] = np.nan  # whole NaN returns, and NaN heights alone
    scan[rng.random(len(scan)) < 0.02, 2] = np.nan
    cfg = [TraversabilityConfig(), TraversabilityConfig(min_opacity=0.0, full_opacity=1.0, lethal_min_height=0.0),
           TraversabilityConfig(height_min=-0.5, height_max=0.3, resolution=0.07, lethal_min_size=0.2)][seed % 3]
    both(xyz, cost, opacity, T, _sloped_ground(T, rng, 0.3), cfg, scan_xyz=scan)
    # strided (non-contiguous) inputs
    both(xyz[::2], cost[::2], opacity[::2], T, FlatGround(0.1), cfg, scan_xyz=scan)


def test_empty_and_all_nan_identical():
    T = np.eye(4)
    e = np.zeros((0, 3), np.float32)
    both(e, np.zeros(0, np.float32), np.zeros(0, np.float32), T, FlatGround(0.0), TraversabilityConfig(), scan_xyz=e)
    nan = np.full((50, 3), np.nan, np.float32)
    both(nan, np.full(50, np.nan, np.float32), np.full(50, np.nan, np.float32), T, FlatGround(0.0),
         TraversabilityConfig(), scan_xyz=nan)
    far = np.full((50, 3), 1e6, np.float32)
    both(far, np.ones(50, np.float32), np.ones(50, np.float32), T, FlatGround(np.nan), TraversabilityConfig())


def test_simulator_gsplat_samples_identical():
    """GSplat samples of S4 frames and the mapper's own ground estimate (the LiDAR ESDF estimator)."""
    pytest.importorskip("torch")
    from splatblox_ros.benchmarks.gsplat_mapper import _s4_frames  # noqa: PLC0415 - the benchmark's frames
    from splatblox_ros.core.gsplat import GSplatConfig  # noqa: PLC0415 - torch
    from splatblox_ros.core.traversability.pipeline import MapperConfig, TraversabilityMapper  # noqa: PLC0415
    from splatblox_ros.core.traversability.volume import make_cost_volume  # noqa: PLC0415

    frames, cam = _s4_frames(3)
    m = TraversabilityMapper(make_cost_volume("gsplat", GSplatConfig(max_gaussians=20_000, max_iterations=1)),
                             MapperConfig(backend="gsplat"))
    for k, (pts, cost, T_base, T_cam) in enumerate(frames):
        m.volume.integrate(pts, k, cost, cam, T_cam)
        for fraction in (0.0, 1.0):
            xyz, c, o = m.volume.sample_points(fraction)
            ground = m.estimate_ground(pts, T_base)
            for cfg in (m.trav, CONFIGS[1]):
                both(xyz, c, o, T_base, ground, cfg, scan_xyz=pts)


@pytest.mark.parametrize("support_radius", [0.0, 0.3])
@pytest.mark.parametrize("raised_post", [False, True])
def test_low_lethal_patch_rule_identical(support_radius, raised_post):
    """A lethal-coloured ground patch alone (no raised lethal point: every low one dropped), and with a
    post beside it, at a support radius of 0 and 0.3 m."""
    rng = np.random.default_rng(7)
    n = 20_000
    xyz = np.column_stack([rng.uniform(0, 3, n), rng.uniform(-2, 2, n), rng.normal(0, 0.04, n)]).astype(np.float32)
    cost = np.where(np.hypot(xyz[:, 0] - 1.5, xyz[:, 1]) < 0.6, 1.0, 0.2).astype(np.float32)
    opacity = rng.uniform(0.3, 1.0, n).astype(np.float32)
    if raised_post:
        post = np.column_stack([rng.normal(2.0, 0.03, 500), rng.normal(0.2, 0.03, 500), rng.uniform(0, 1, 500)])
        xyz = np.concatenate([xyz, post.astype(np.float32)])
        cost = np.concatenate([cost, np.ones(500, np.float32)])
        opacity = np.concatenate([opacity, np.full(500, 0.9, np.float32)])
    cfg = TraversabilityConfig(lethal_support_radius=support_radius)
    both(xyz, cost, opacity, np.eye(4), FlatGround(0.0), cfg, scan_xyz=xyz[::7])
