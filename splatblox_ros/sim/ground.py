"""Non-flat ground: an analytic heightfield (gentle slope plus bumps of a few centimetres) and a
raster of ground-surface classes.

All coordinates are in the world frame (``odom`` in the simulator: x, y horizontal, z up, metres).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Heightfield:
    """``z(x, y) = z0 + sx*x + sy*y + sum_k a_k * sin(kx_k*x + ky_k*y + phi_k)``.

    Attributes:
        z0: [m] height at the origin.
        slope: (sx, sy) [m/m] planar slope.
        amplitudes: [K] [m] bump amplitudes (a few centimetres).
        wavevectors: [K, 2] [rad/m] bump wave vectors.
        phases: [K] [rad].
    """

    z0: float = 0.0
    slope: tuple[float, float] = (0.0, 0.0)
    amplitudes: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wavevectors: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    phases: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        a = np.asarray(self.amplitudes, np.float64).ravel()
        w = np.asarray(self.wavevectors, np.float64).reshape(-1, 2)
        p = np.asarray(self.phases, np.float64).ravel()
        if not (a.size == w.shape[0] == p.size):
            raise ValueError(f"amplitudes, wavevectors and phases must have the same length, got {a.size}, {w.shape[0]}, {p.size}")
        if np.any(np.abs(self.slope) > 0.3):
            raise ValueError(f"slope must be within [-0.3, 0.3] m/m, got {self.slope}")
        # plain floats: numpy float64 scalars would promote float32 ray arrays to float64 (NEP 50)
        object.__setattr__(self, "z0", float(self.z0))
        object.__setattr__(self, "slope", (float(self.slope[0]), float(self.slope[1])))
        object.__setattr__(self, "amplitudes", a)
        object.__setattr__(self, "wavevectors", w)
        object.__setattr__(self, "phases", p)

    @classmethod
    def random(cls, rng: np.random.Generator, max_slope: float = 0.03, bump_amplitude: float = 0.04, n_bumps: int = 3) -> Heightfield:
        """Gentle random terrain: slope up to ``max_slope`` and bumps of ``bump_amplitude`` metres over 2-10 m."""
        slope = tuple(rng.uniform(-max_slope, max_slope, 2))
        wavelengths = rng.uniform(2.0, 10.0, n_bumps)
        angles = rng.uniform(0, 2 * np.pi, n_bumps)
        k = (2 * np.pi / wavelengths)[:, None] * np.stack([np.cos(angles), np.sin(angles)], 1)
        amps = rng.uniform(0.4, 1.0, n_bumps) * bump_amplitude / np.sqrt(n_bumps)
        return cls(0.0, slope, amps, k, rng.uniform(0, 2 * np.pi, n_bumps))

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height [m] at (x, y) (any broadcastable shapes); same dtype as ``x``."""
        dt = np.result_type(x, np.float32)
        z = self.z0 + self.slope[0] * x + self.slope[1] * y
        for a, (kx, ky), p in zip(self.amplitudes, self.wavevectors, self.phases):
            z = z + dt.type(a) * np.sin(dt.type(kx) * x + dt.type(ky) * y + dt.type(p))
        return np.asarray(z, dtype=dt)

    def gradient(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(dz/dx, dz/dy) at (x, y)."""
        dt = np.result_type(x, np.float32)
        gx = np.full(np.shape(x), self.slope[0], dt)
        gy = np.full(np.shape(x), self.slope[1], dt)
        for a, (kx, ky), p in zip(self.amplitudes, self.wavevectors, self.phases):
            c = dt.type(a) * np.cos(dt.type(kx) * x + dt.type(ky) * y + dt.type(p))
            gx = gx + dt.type(kx) * c
            gy = gy + dt.type(ky) * c
        return gx, gy

    def normal(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Unit up-facing normals [..., 3]."""
        gx, gy = self.gradient(x, y)
        inv = 1.0 / np.sqrt(gx * gx + gy * gy + 1.0)
        return np.stack([-gx * inv, -gy * inv, inv], axis=-1)

    def max_bump(self) -> float:
        """Largest deviation [m] of the surface from its mean plane."""
        return float(np.sum(np.abs(self.amplitudes)))

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, max_t: float, iterations: int = 3) -> np.ndarray:
        """Ray parameters ``t`` [N] where rays ``origins + t*dirs`` meet the ground, ``inf`` if none
        within ``max_t``. ``origins`` [N, 3] or [3], ``dirs`` [N, 3] (unit). Starts at the mean
        plane, then refines with Newton steps using the planar slope as the Jacobian (the bumps are
        gentle, so this converges in a few steps for rays that descend)."""
        origins = np.asarray(origins, dirs.dtype)
        single = origins.ndim == 1  # one origin for all rays (a sensor): scalars, no gathers
        ox, oy, oz = (float(v) for v in origins) if single else (origins[:, 0], origins[:, 1], origins[:, 2])
        dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
        sx, sy = self.slope
        denom = dz - sx * dx - sy * dy  # d/dt of (ray z - plane z)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.z0 + sx * ox + sy * oy - oz) / denom
            descending = denom < -1e-4
            t = np.where(descending & (t > 0), t, np.inf).astype(dirs.dtype)
            live = np.isfinite(t) & (t < max_t + 5.0)
            if not np.any(live) or self.amplitudes.size == 0:
                return np.where(t <= max_t, t, np.inf).astype(dirs.dtype)
            idx = np.nonzero(live)[0]
            tl = t[idx]
            dxl, dyl, dzl, dn = dx[idx], dy[idx], dz[idx], denom[idx]
            oxl, oyl, ozl = (ox, oy, oz) if single else (ox[idx], oy[idx], oz[idx])
            for _ in range(iterations):
                f = ozl + tl * dzl - self.height(oxl + tl * dxl, oyl + tl * dyl)
                tl = tl - f / dn
            t[idx] = np.where(tl > 0, tl, np.inf)
        return np.where(t <= max_t, t, np.inf).astype(dirs.dtype)


@dataclass
class GroundMap:
    """Ground-surface classes on a raster over the world's bounds.

    Attributes:
        class_id: [rows, cols] uint8 ground class ids (row ~ +y, col ~ +x).
        origin: (x, y) [m] of cell (0, 0)'s centre.
        resolution: [m] cell size.
        default_id: class returned outside the raster.
    """

    class_id: np.ndarray
    origin: tuple[float, float]
    resolution: float
    default_id: int

    @classmethod
    def filled(cls, bounds: tuple[float, float, float, float], resolution: float, class_id: int) -> GroundMap:
        """A raster covering ``bounds`` = (xmin, xmax, ymin, ymax) [m] with one class."""
        xmin, xmax, ymin, ymax = bounds
        cols = int(np.ceil((xmax - xmin) / resolution)) + 1
        rows = int(np.ceil((ymax - ymin) / resolution)) + 1
        return cls(np.full((rows, cols), class_id, np.uint8), (xmin, ymin), resolution, class_id)

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(X, Y) [rows, cols]."""
        r, c = self.class_id.shape
        return np.meshgrid(self.origin[0] + self.resolution * np.arange(c), self.origin[1] + self.resolution * np.arange(r))

    def paint_polygon(self, polygon: np.ndarray, class_id: int) -> None:
        """Set cells whose centre lies inside ``polygon`` [K, 2] (world xy) to ``class_id``."""
        X, Y = self.cell_centres()
        self.class_id[points_in_polygon(np.stack([X.ravel(), Y.ravel()], 1), polygon).reshape(X.shape)] = class_id

    def paint_disc(self, centre, radius: float, class_id: int) -> None:
        X, Y = self.cell_centres()
        self.class_id[(X - centre[0]) ** 2 + (Y - centre[1]) ** 2 <= radius**2] = class_id

    def paint_mask(self, fn, class_id: int) -> None:
        """Set cells where ``fn(X, Y)`` (boolean, vectorised) holds."""
        X, Y = self.cell_centres()
        self.class_id[fn(X, Y)] = class_id

    def lookup(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground class id (uint8) at points (x, y) [N]."""
        col = np.floor((x - self.origin[0]) / self.resolution + 0.5).astype(np.int64)
        row = np.floor((y - self.origin[1]) / self.resolution + 0.5).astype(np.int64)
        r, c = self.class_id.shape
        inside = (row >= 0) & (row < r) & (col >= 0) & (col < c)
        out = np.full(np.shape(x), self.default_id, np.uint8)
        out[inside] = self.class_id[row[inside], col[inside]]
        return out


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule: which of ``points`` [N, 2] lie inside ``polygon`` [K, 2]. Vectorised over points
    and edges ([N, K] work)."""
    p = np.asarray(points, np.float64)
    a = np.asarray(polygon, np.float64)
    b = np.roll(a, -1, axis=0)
    px, py = p[:, 0:1], p[:, 1:2]
    cond = (a[None, :, 1] > py) != (b[None, :, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = a[None, :, 0] + (py - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (b[None, :, 1] - a[None, :, 1])
    crossings = cond & (px < xint)
    return (np.count_nonzero(crossings, axis=1) % 2) == 1
