"""The LiDAR ESDF path's speed-ups give the outputs of the code they replaced.

Each ``_ref_*`` function below is the implementation as it was before its speed-up, kept here as
the reference (the gsplat pattern: a slow twin the tests compare against). The inputs are real
simulator scans (S1: bushes and a tree on mulch; S2: trees and bushes on rocky ground; OS1-32, 1024 columns, the robot moving
0.5 m per scan so the window re-centres), the arguments the mapper passes on them, and random
lattices. Outputs are compared with ``np.array_equal`` (NaN == NaN) unless a test says otherwise.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import fields

import numpy as np
import pytest
from scipy import ndimage

from splatblox_ros.core.esdf import LidarEsdfConfig
from splatblox_ros.core.esdf import ground as G
from splatblox_ros.core.esdf import mapper as M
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


def _ref_kth_smallest_per_bin(bins: np.ndarray, values: np.ndarray, nbins: int, k: int) -> np.ndarray:
    out = np.full(nbins, np.inf, dtype=np.float32)
    if len(bins) == 0:
        return out
    if k == 1:
        np.minimum.at(out, bins, values.astype(np.float32))
        return out
    order = np.lexsort((values, bins))
    sb, sv = bins[order], values[order]
    first = np.searchsorted(sb, np.arange(nbins), side="left")
    count = np.searchsorted(sb, np.arange(nbins), side="right") - first
    ok = count >= k
    out[ok] = sv[first[ok] + k - 1]
    return out


class _RefMapper(M.LidarEsdfMapper):
    """The mapper with the code before the speed-ups (the module functions are swapped in by ``_reference``)."""

    def _update_occupancy(
        self, p_odom: np.ndarray, h: np.ndarray, known: np.ndarray, obstacle: np.ndarray, h_sensor: float,
        stats: M.IntegrationStats,
    ) -> None:
        """The pre-speed-up occupancy update (np.add.at difference array, np.unique hits)."""
        cfg, res = self.cfg, self._res
        rows, cols = self._rows, self._cols
        top = cfg.max_obstacle_height
        # sensor cell and its centre (the polar table's origin)
        sc = int(math.floor(self._sensor_xyz[0] / res)) - self._ix0
        sr = int(math.floor(self._sensor_xyz[1] / res)) - self._iy0
        ox, oy = (self._ix0 + sc + 0.5) * res, (self._iy0 + sr + 0.5) * res

        # hits: obstacle points' cells
        col = np.floor(p_odom[:, 0] / res).astype(np.int64) - self._ix0
        row = np.floor(p_odom[:, 1] / res).astype(np.int64) - self._iy0
        hit_flat = np.unique(row[obstacle] * cols + col[obstacle])

        # Each beam clears, in 2D, the part of its path where it runs below the band's top
        # (height linear along the beam from the sensor's to the point's height above ground):
        # a beam passing over a car at 1.3 m does not clear the car. Intervals are accumulated
        # per (sector, range bin) with a difference array.
        nb, nrng = cfg.azimuth_bins, self._n_range
        dx = p_odom[known, 0] - ox
        dy = p_odom[known, 1] - oy
        r2 = np.hypot(dx, dy)
        hp = h[known]
        b = self._azimuth_bin(dx, dy)
        hs = np.float32(h_sensor)
        with np.errstate(divide="ignore", invalid="ignore"):
            if hs <= top:
                u_a = np.zeros_like(hp)
                u_b = np.where(hp <= top, 1.0, (top - hs) / (hp - hs))
            else:
                u_a = np.where(hp < top, (hs - top) / (hs - hp), 1.0)
                u_b = np.where(hp < top, 1.0, 0.0)
        # a beam ending on an obstacle stops short of it; one ending on the ground clears its own cell
        ob = obstacle[known]
        end = np.where(u_b >= 1.0, np.where(ob, r2 - cfg.clear_margin, r2 + 0.5 * res), u_b * r2)
        ia = np.clip(np.ceil(u_a * r2 / res), 0, nrng).astype(np.int64)
        ib = np.clip(np.floor(end / res), 0, nrng).astype(np.int64)
        ok = ib > ia
        diff = np.zeros((nb, nrng + 2), dtype=np.int32)
        np.add.at(diff, (b[ok], ia[ok]), 1)
        np.add.at(diff, (b[ok], ib[ok]), -1)
        cleared = np.cumsum(diff, axis=1)[:, : nrng + 1] > 0
        # no clearing behind the nearest obstacle of a sector (nor of its neighbours)
        near = _ref_kth_smallest_per_bin(b[ob], r2[ob], nb, cfg.clear_block_points)
        e = cfg.clear_erode_bins
        if e > 0:
            near = np.stack([np.roll(near, s) for s in range(-e, e + 1)]).min(axis=0)  # 2e+1 shifted copies
        cap = np.floor(np.maximum(near - cfg.clear_margin, 0.0) / res)
        cleared &= np.arange(nrng + 1)[None, :] < cap[:, None]
        cleared[:, nrng] = False

        miss = np.zeros((rows, cols), dtype=bool)
        if 0 <= sr < rows and 0 <= sc < cols and cleared.any():
            table = self._polar_table()
            view = table[rows - 1 - sr : 2 * rows - 1 - sr, cols - 1 - sc : 2 * cols - 1 - sc]
            # only the box the clearing can reach
            reach = int(np.flatnonzero(cleared.any(axis=0)).max()) + 1
            r_lo, r_hi = max(sr - reach, 0), min(sr + reach + 1, rows)
            c_lo, c_hi = max(sc - reach, 0), min(sc + reach + 1, cols)
            miss[r_lo:r_hi, c_lo:c_hi] = cleared.reshape(-1)[view[r_lo:r_hi, c_lo:c_hi]]

        lo = self._logodds
        np.add(lo, cfg.log_odds_miss, out=lo, where=miss)
        lo_flat = lo.reshape(-1)
        miss_flat = miss.reshape(-1)
        # a cell hit this scan is not also missed
        lo_flat[hit_flat] += cfg.log_odds_hit - cfg.log_odds_miss * miss_flat[hit_flat]
        np.clip(lo, cfg.log_odds_min, cfg.log_odds_max, out=lo)
        self._observed |= miss
        self._observed.reshape(-1)[hit_flat] = True
        stats.n_hit_cells = int(len(hit_flat))
        stats.n_cleared_cells = int(miss.sum())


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
        x, y = x0 + 0.5 * k * np.cos(yaw), y0 + 0.5 * k * np.sin(yaw)
        T = w.ground_pose(x, y, yaw + 0.05 * np.sin(k)) @ robot.T_base_lidar
        stamp = 100_000_000_000 + k * 100_000_000
        s = w.lidar_scan(T, stamp)
        pts = np.stack([s["x"], s["y"], s["z"]], axis=-1).reshape(-1, 3)
        keep = np.isfinite(pts).all(axis=1) & (np.abs(pts).sum(axis=1) > 0)
        out.append((np.ascontiguousarray(pts[keep], dtype=np.float32), T, stamp))
    return out


@pytest.fixture(scope="module")
def scans() -> dict[str, list[tuple[np.ndarray, np.ndarray, int]]]:
    return {name: _sim_scans(name, 7) for name in ("S1", "S2")}


@pytest.fixture(scope="module")
def ground_calls(scans) -> list[tuple[np.ndarray, tuple[float, float], tuple[int, int], G.GroundConfig, np.ndarray]]:
    """The arguments ``LidarEsdfMapper.integrate`` passes to ``estimate_ground_coarse`` on the scans."""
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


# ---------------------------------------------------------------- mapper
@contextmanager
def _reference():
    """The module functions the mapper calls, swapped for their references while a reference runs."""
    mp = pytest.MonkeyPatch()
    for mod, name, ref in _REFERENCES:
        mp.setattr(mod, name, ref)
    try:
        yield
    finally:
        mp.undo()


# (module, name, reference) of the replaced module functions
_REFERENCES: list[tuple[object, str, object]] = [
    (G, "slope_cone", _ref_slope_cone),
]


def _mapper_outputs(m: M.LidarEsdfMapper, pts: np.ndarray, T: np.ndarray, stamp: int) -> dict[str, object]:
    st = m.integrate(pts, T, stamp)
    esdf = m.esdf()
    g = m.last_ground
    return {
        "stats": {f.name: getattr(st, f.name) for f in fields(st) if f.name != "timings_ms"},
        "esdf": esdf.data.copy(), "esdf_frame": (esdf.origin, esdf.resolution, esdf.z),
        "log_odds": m.log_odds().data, "observed": m.observed(), "ground_map": m.ground_coarse().data,
        "ground": m.ground().data.copy(), "scan_ground": (g.height, g.supported, g.n_ground, g.n_outliers),
    }


def test_mapper_integrate_and_esdf_match_the_reference(scans) -> None:
    """Every output of a scan sequence: stats, ESDF, occupancy, ground maps (the window re-centres)."""
    robot = load_robot("ghost")
    for seq in scans.values():
        new = M.LidarEsdfMapper(LidarEsdfConfig(), robot_height=robot.height)
        ref = _RefMapper(LidarEsdfConfig(), robot_height=robot.height)
        recentred = False
        for pts, T, stamp in seq:
            a = _mapper_outputs(new, pts, T, stamp)
            with _reference():
                b = _mapper_outputs(ref, pts, T, stamp)
            recentred |= a["stats"]["recentred"]
            assert a["stats"] == b["stats"]
            assert a["esdf_frame"] == b["esdf_frame"]
            for key in ("esdf", "log_odds", "observed", "ground_map", "ground"):
                assert _equal(a[key], b[key]), key
            for x, y in zip(a["scan_ground"], b["scan_ground"]):
                assert _equal(x, y)
        assert recentred  # the sequences exercise the window's move


def test_kth_smallest_per_bin_matches_a_lexicographic_sort() -> None:
    rng = np.random.default_rng(1)
    for t in range(100):
        n, nb = int(rng.integers(0, 3000)), int(rng.integers(1, 800))
        bins = rng.integers(0, nb, n)
        values = rng.normal(0.0, rng.choice([1e-3, 1.0, 30.0]), n)
        values = values.astype(np.float32 if t % 2 else np.float64)
        values[rng.random(n) < 0.1] = 0.0
        values[rng.random(n) < 0.05] = -0.0
        for k in (1, 2, 3):
            assert _equal(M._kth_smallest_per_bin(bins, values, nb, k), _ref_kth_smallest_per_bin(bins, values, nb, k))
