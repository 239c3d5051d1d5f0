"""The LiDAR ESDF path's speed-ups give the outputs of the code they replaced.

Each ``_ref_*`` function below is the implementation as it was before its speed-up, kept here as
the reference (the gsplat pattern: a slow twin the tests compare against). The inputs are real
simulator scans (forest S1 and the sloped scenario S4, OS1-32 1024 columns, the robot moving
0.25 m per scan so the window re-centres), the arguments the mapper passes on them, and random
lattices. Outputs are compared with ``np.array_equal`` (NaN == NaN) unless a test says otherwise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from splatblox_ros.core.esdf import LidarEsdfConfig
from splatblox_ros.core.esdf import ground as G
from splatblox_ros.core.robot import load_robot
from splatblox_ros.sim import make_scenario
from splatblox_ros.sim.lidar import LidarConfig

_BIG = np.float32(1e6)


# ---------------------------------------------------------------- references (the code before)
def _ref_slope_cone(z: np.ndarray, step: float, max_iter: int | None = None) -> np.ndarray:
    g = np.where(np.isfinite(z), z, _BIG).astype(np.float32)
    d = np.array([[math.sqrt(2), 1, math.sqrt(2)], [1, 0, 1], [math.sqrt(2), 1, math.sqrt(2)]], dtype=np.float32)
    structure = -step * d
    n = max_iter if max_iter is not None else z.shape[0] + z.shape[1]
    for _ in range(n):
        nxt = ndimage.grey_erosion(g, structure=structure, mode="nearest")
        if np.array_equal(nxt, g):
            break
        g = nxt
    g[g >= _BIG * 0.5] = np.nan
    return g


# ---------------------------------------------------------------- inputs
def _sim_scans(name: str, n: int) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """``n`` OS1 scans ([N, 3] float32 finite returns, lidar frame), their poses and stamps."""
    robot = load_robot("ghost")
    sc = make_scenario(name, 1000, robot, lidar=LidarConfig.from_robot(robot.lidar, rate_hz=10.0))
    w = sc.world
    x0, y0, _ = sc.start
    yaw = float(np.arctan2(sc.goal[1] - y0, sc.goal[0] - x0))
    out = []
    for k in range(n):
        x, y = x0 + 0.25 * k * np.cos(yaw), y0 + 0.25 * k * np.sin(yaw)
        T = w.ground_pose(x, y, yaw + 0.05 * np.sin(k)) @ robot.T_base_lidar
        stamp = 100_000_000_000 + k * 100_000_000
        s = w.lidar_scan(T, stamp)
        pts = np.stack([s["x"], s["y"], s["z"]], axis=-1).reshape(-1, 3)
        keep = np.isfinite(pts).all(axis=1) & (np.abs(pts).sum(axis=1) > 0)
        out.append((np.ascontiguousarray(pts[keep], dtype=np.float32), T, stamp))
    return out


@pytest.fixture(scope="module")
def scans() -> dict[str, list[tuple[np.ndarray, np.ndarray, int]]]:
    return {name: _sim_scans(name, 6) for name in ("S1", "S4")}


@pytest.fixture(scope="module")
def ground_calls(scans) -> list[tuple[np.ndarray, tuple[float, float], tuple[int, int], G.GroundConfig, np.ndarray]]:
    """The arguments ``LidarEsdfMapper.integrate`` passes to ``estimate_ground_coarse`` on the scans."""
    from splatblox_ros.core.esdf import mapper as M

    calls = []
    real = M.estimate_ground_coarse

    def spy(points, origin, shape, cfg, prior):
        calls.append((points.copy(), origin, shape, cfg, prior.copy()))
        return real(points, origin, shape, cfg, prior)

    robot = load_robot("ghost")
    mp = pytest.MonkeyPatch()
    mp.setattr(M, "estimate_ground_coarse", spy)
    try:
        for seq in scans.values():
            m = M.LidarEsdfMapper(LidarEsdfConfig(), robot_height=robot.height)
            for pts, T, stamp in seq:
                m.integrate(pts, T, stamp)
    finally:
        mp.undo()
    return calls


def _equal(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


# ---------------------------------------------------------------- ground
def test_slope_cone_matches_iterated_grey_erosion(ground_calls) -> None:
    cfg = ground_calls[0][3]
    step = cfg.max_slope * cfg.cell_size
    # the cone inputs of the mapper's scans: each scan's own low quantiles under its prior
    for points, origin, shape, c, prior in ground_calls:
        flat, inside = G._cell_index(points[:, :2], origin, c.cell_size, shape)
        z_low, _ = G._supported_low(flat[inside], points[inside, 2], shape, c)
        cone_in = np.fmin(np.where(np.isfinite(z_low), z_low, prior), prior + c.ground_tolerance)
        assert _equal(G.slope_cone(cone_in, step), _ref_slope_cone(cone_in, step))
    rng = np.random.default_rng(0)
    for t in range(200):
        r, c = rng.integers(1, 30, 2)
        z = (rng.normal(0.0, 3.0, (r, c)) * rng.choice([1e-3, 1.0, 100.0])).astype(np.float32)
        z[rng.random((r, c)) < rng.random()] = np.nan
        step = float(rng.choice([0.01, 0.1, 0.2887, 1.0, 3.0]))
        max_iter = None if t % 3 else int(rng.integers(1, 5))
        assert _equal(G.slope_cone(z, step, max_iter), _ref_slope_cone(z, step, max_iter))
