"""A tiny analytic LiDAR scene for the ESDF tests (until/besides the simulator).

Ground is a plane ``z = gx * x + gy * y + g0``; obstacles are vertical cylinders (trunks) and
axis-aligned boxes standing on it. ``os1_scan`` ray-casts an Ouster OS1-32-like pattern
(32 beams over a 45 degree vertical field, 1024 columns) exactly, with Gaussian range noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Scene:
    ground: tuple[float, float, float] = (0.0, 0.0, 0.0)  # gx, gy, g0
    cylinders: list[tuple[float, float, float, float]] = field(default_factory=list)  # x, y, radius, height
    boxes: list[tuple[float, float, float, float, float]] = field(default_factory=list)  # xmin, ymin, xmax, ymax, height

    def ground_z(self, x, y):
        gx, gy, g0 = self.ground
        return gx * np.asarray(x) + gy * np.asarray(y) + g0

    def distance_2d(self, xy: np.ndarray) -> np.ndarray:
        """Analytic 2D distance [N] from points [N, 2] to the nearest obstacle footprint surface (negative inside)."""
        xy = np.asarray(xy, dtype=np.float64)
        d = np.full(len(xy), np.inf)
        for cx, cy, r, _ in self.cylinders:
            d = np.minimum(d, np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) - r)
        for x0, y0, x1, y1, _ in self.boxes:
            qx = np.maximum(x0 - xy[:, 0], xy[:, 0] - x1)
            qy = np.maximum(y0 - xy[:, 1], xy[:, 1] - y1)
            outside = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0))
            d = np.minimum(d, outside + np.minimum(np.maximum(qx, qy), 0.0))
        return d


def os1_directions(beams: int = 32, columns: int = 1024, vfov_deg: float = 45.0) -> np.ndarray:
    """Unit ray directions [beams * columns, 3] in the sensor frame (x forward, z up)."""
    el = np.deg2rad(np.linspace(-vfov_deg / 2, vfov_deg / 2, beams))
    az = np.linspace(0, 2 * np.pi, columns, endpoint=False)
    E, A = np.meshgrid(el, az, indexing="ij")
    return np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)


def cast(scene: Scene, origin: np.ndarray, dirs: np.ndarray, max_range: float = 60.0) -> np.ndarray:
    """Exact first hits [N] (ray parameter t, inf for none) of world-frame rays from ``origin``."""
    o = np.asarray(origin, dtype=np.float64)
    d = np.asarray(dirs, dtype=np.float64)
    best = np.full(len(d), np.inf)
    gx, gy, g0 = scene.ground
    # plane: z - gx x - gy y - g0 = 0
    n = np.array([-gx, -gy, 1.0])
    denom = d @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (g0 - o @ n) / denom
    best = np.where((t > 1e-6) & np.isfinite(t), np.minimum(best, t), best)
    for cx, cy, r, hgt in scene.cylinders:
        px, py = o[0] - cx, o[1] - cy
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2 * (px * d[:, 0] + py * d[:, 1])
        c = px * px + py * py - r * r
        disc = b * b - 4 * a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            t1 = (-b - np.sqrt(disc)) / (2 * a)
        z = o[2] + t1 * d[:, 2]
        top = scene.ground_z(cx, cy) + hgt
        ok = (disc > 0) & (t1 > 1e-6) & (z <= top)
        best = np.where(ok, np.minimum(best, t1), best)
    for x0, y0, x1, y1, hgt in scene.boxes:
        top = scene.ground_z((x0 + x1) / 2, (y0 + y1) / 2) + hgt
        lo = np.array([x0, y0, -1e3])
        hi = np.array([x1, y1, top])
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo - o) / d
            tb = (hi - o) / d
        tmin = np.nanmax(np.minimum(ta, tb), axis=1)
        tmax = np.nanmin(np.maximum(ta, tb), axis=1)
        ok = (tmax >= tmin) & (tmin > 1e-6)
        best = np.where(ok, np.minimum(best, tmin), best)
    best[best > max_range] = np.inf
    return best


def os1_scan(
    scene: Scene, T_world_sensor: np.ndarray, noise: float = 0.01, rng: np.random.Generator | None = None
) -> np.ndarray:
    """Points [beams*columns, 3] float32 in the sensor frame; NaN rows where a beam has no return."""
    rng = rng or np.random.default_rng(0)
    d_s = os1_directions()
    R, o = T_world_sensor[:3, :3], T_world_sensor[:3, 3]
    t = cast(scene, o, d_s @ R.T)
    t = t + rng.normal(0.0, noise, size=t.shape)
    with np.errstate(invalid="ignore"):
        pts = d_s * t[:, None]
    pts[~np.isfinite(t)] = np.nan
    return pts.astype(np.float32)


def pose(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = (x, y, z)
    return T
