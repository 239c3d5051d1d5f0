"""The dynamic window approach (Fox, Burgard, Thrun 1997) on a 2D laser scan: a classical baseline.

The scan comes from the LiDAR's obstacle band (points between ``band_min`` and ``band_max`` above the
local ground), binned by bearing into ``beams`` ranges. Each control cycle samples (v, w) in the
dynamic window reachable within one cycle under the acceleration limits, rolls each pair out as a
circular arc for ``sim_time``, discards arcs that hit an obstacle (distance to the nearest scan point
below the robot's collision radius) or that could not stop before it (v^2 / 2a > clearance), and picks
the best ``heading_weight * heading + clearance_weight * clearance + velocity_weight * velocity``
(each normalised over the admissible set, as in the paper). Vectorised over pairs, steps and points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


def _pos(name: str, v: float) -> None:
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be > 0, got {v}")


@dataclass(frozen=True)
class DwaConfig:
    """Attributes (SI units):
    sim_time: arc length in time [s]; dt: its step [s]; control_period: cycle [s].
    v_samples, w_samples: grid of the dynamic window.
    heading_weight, clearance_weight, velocity_weight: objective weights (Fox et al.'s alpha, beta, gamma).
    clearance_cap: clearance above this counts as this much [m].
    safety_margin: added to the robot's collision radius [m].
    beams, max_range: laser scan binning [-, m]; band_min, band_max: obstacle band above ground [m].
    """

    sim_time: float = 2.0
    dt: float = 0.1
    control_period: float = 0.1
    v_samples: int = 11
    w_samples: int = 21
    heading_weight: float = 0.2
    clearance_weight: float = 0.4
    velocity_weight: float = 0.2
    clearance_cap: float = 2.0
    safety_margin: float = 0.05
    beams: int = 720
    max_range: float = 20.0
    band_min: float = 0.15
    band_max: float = 1.0

    def __post_init__(self) -> None:
        for n in ("sim_time", "dt", "control_period", "clearance_cap", "max_range"):
            _pos(n, getattr(self, n))
        if self.v_samples < 2 or self.w_samples < 2:
            raise ValueError(f"v_samples and w_samples must be >= 2, got {self.v_samples}, {self.w_samples}")
        if self.beams < 8:
            raise ValueError(f"beams must be >= 8, got {self.beams}")
        if not self.band_max > self.band_min:
            raise ValueError(f"band_max must be > band_min, got {self.band_max} <= {self.band_min}")


def laserscan_from_points(points_base: np.ndarray, height_above_ground: np.ndarray, cfg: DwaConfig) -> np.ndarray:
    """Ranges [beams] (bearing -pi .. pi, robot frame) of the nearest obstacle-band point per bearing.

    Args:
        points_base: [N, 3] points in the robot frame (x forward, y left).
        height_above_ground: [N] height of each point above the local ground [m].
    Returns: [beams] float64 ranges, ``max_range`` where a bearing saw nothing.
    """
    p = np.asarray(points_base, dtype=np.float64)
    h = np.asarray(height_above_ground, dtype=np.float64)
    keep = (h >= cfg.band_min) & (h <= cfg.band_max) & np.isfinite(p).all(axis=1)
    p = p[keep]
    r = np.hypot(p[:, 0], p[:, 1])
    b = ((np.arctan2(p[:, 1], p[:, 0]) + np.pi) / (2 * np.pi) * cfg.beams).astype(np.int64) % cfg.beams
    ranges = np.full(cfg.beams, cfg.max_range)
    np.minimum.at(ranges, b, np.minimum(r, cfg.max_range))
    return ranges


def scan_points(ranges: np.ndarray, max_range: float) -> np.ndarray:
    """[M, 2] robot-frame obstacle points of a scan (bins that saw something)."""
    n = ranges.size
    ang = -np.pi + (np.arange(n) + 0.5) * 2 * np.pi / n
    hit = ranges < max_range
    return np.stack([ranges[hit] * np.cos(ang[hit]), ranges[hit] * np.sin(ang[hit])], axis=1)


class DwaPlanner:
    """One DWA controller for a (v, w) robot with limits ``v_min..v_max``, ``|w| <= w_max``."""

    def __init__(self, cfg: DwaConfig, v_max: float, v_min: float, w_max: float, a_max: float, aw_max: float,
                 collision_radius: float) -> None:
        self.cfg = cfg
        self.v_max, self.v_min, self.w_max = v_max, max(0.0, v_min), w_max  # DWA drives forward
        self.a_max, self.aw_max = a_max, aw_max
        self.radius = collision_radius + cfg.safety_margin

    def compute(self, v: float, w: float, goal_base: np.ndarray, ranges: np.ndarray) -> tuple[float, float, dict]:
        """Best (v, w) for the current velocity, the goal in the robot frame [2] and a scan [beams]."""
        c = self.cfg
        dv, dw = self.a_max * c.control_period, self.aw_max * c.control_period
        vs = np.linspace(max(self.v_min, v - dv), min(self.v_max, v + dv), c.v_samples)
        ws = np.linspace(max(-self.w_max, w - dw), min(self.w_max, w + dw), c.w_samples)
        V, W = (a.ravel() for a in np.meshgrid(vs, ws, indexing="ij"))
        t = np.arange(1, int(round(c.sim_time / c.dt)) + 1) * c.dt  # [S]
        yaw = W[:, None] * t[None, :]  # [K, S]
        straight = np.abs(W) < 1e-6
        Ws = np.where(straight, 1.0, W)
        x = np.where(straight[:, None], V[:, None] * t, V[:, None] / Ws[:, None] * np.sin(yaw))
        y = np.where(straight[:, None], 0.0, V[:, None] / Ws[:, None] * (1 - np.cos(yaw)))
        obs = scan_points(ranges, c.max_range)
        # only points an arc can come within clearance_cap + radius of matter for the clearance
        reach = max(abs(self.v_max), abs(self.v_min)) * c.sim_time + self.radius + c.clearance_cap
        obs = obs[np.hypot(obs[:, 0], obs[:, 1]) <= reach]
        if obs.size:
            # exact nearest-point distance per arc sample [K, S] (a KD-tree: O((K S + M) log M))
            d = cKDTree(obs).query(np.stack([x.ravel(), y.ravel()], -1))[0].reshape(x.shape)
            hit = d < self.radius
            first = np.where(hit.any(1), hit.argmax(1), t.size)
            clearance = np.where(hit.any(1), V * t[np.maximum(first - 1, 0)], np.minimum(d.min(1) - self.radius, c.clearance_cap))
            clearance = np.minimum(np.maximum(clearance, 0.0), c.clearance_cap)
            admissible = ~hit.any(1) | (V**2 / (2 * self.a_max) < clearance)
            admissible &= ~hit[:, : max(1, int(0.5 / c.dt))].any(1)  # never drive into contact within 0.5 s
        else:
            clearance = np.full(V.shape, c.clearance_cap)
            admissible = np.ones(V.shape, bool)
        if not admissible.any():
            return self._rotate(ranges, 0)
        gx, gy = float(goal_base[0]), float(goal_base[1])
        bearing = np.arctan2(gy - y[:, -1], gx - x[:, -1]) - yaw[:, -1]
        heading = np.pi - np.abs(np.arctan2(np.sin(bearing), np.cos(bearing)))
        def norm(a):
            a = np.where(admissible, a, np.nan)
            s = np.nansum(a)
            return a / s if s > 0 else np.zeros_like(a)

        score = c.heading_weight * norm(heading) + c.clearance_weight * norm(clearance) + c.velocity_weight * norm(V)
        k = int(np.nanargmax(np.where(admissible, score, np.nan)))
        if V[k] < 0.05 and abs(W[k]) < 0.05 and np.hypot(gx, gy) > 0.5:
            # a local minimum (facing an obstacle with the goal behind it): rotate in place toward
            # the freer side, as move_base's rotate recovery does for DWA
            return self._rotate(ranges, int(admissible.sum()))
        return float(V[k]), float(W[k]), {"admissible": int(admissible.sum()), "clearance": float(clearance[k])}

    def _rotate(self, ranges: np.ndarray, admissible: int) -> tuple[float, float, dict]:
        n = ranges.size
        ang = -np.pi + (np.arange(n) + 0.5) * 2 * np.pi / n
        left = ranges[(ang > 0) & (ang < np.pi / 2)].mean()
        right = ranges[(ang < 0) & (ang > -np.pi / 2)].mean()
        return 0.0, (0.5 if left >= right else -0.5) * self.w_max, {"admissible": admissible, "recovery": "rotate"}
