"""Local ground height: what the cost volume's height band is measured from.

The cost volume keeps only points within a height band above the local ground. The ground comes
through a tiny interface, :class:`GroundModel` (``height_at(xy)``), so the mapper can use the LiDAR
ESDF core's ground estimate when it is available, and the estimator here otherwise: per coarse cell
the lowest point, cells without points filled from the nearest cell that has one, then limited by a
slope bound so a bush whose lowest LiDAR return is 40 cm up cannot lift the ground under itself
above what its neighbours allow.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from scipy import ndimage

from splatblox_ros.core.grid import Grid2D


@runtime_checkable
class GroundModel(Protocol):
    """Anything that answers the ground height at planar odom positions."""

    def height_at(self, xy_odom: np.ndarray) -> np.ndarray:
        """Ground height z [m] at ``xy_odom`` ([N, 2] float, odom frame) -> [N] float64."""
        ...


@dataclass(frozen=True)
class FlatGround:
    """A horizontal ground plane at height ``z`` [m] (odom frame)."""

    z: float = 0.0

    def height_at(self, xy_odom: np.ndarray) -> np.ndarray:
        return np.full(len(np.asarray(xy_odom)), self.z, dtype=np.float64)


@dataclass(frozen=True)
class GridGround:
    """Ground heights on a grid; nearest cell, clamped to the border outside it."""

    heights: Grid2D  # [rows, cols] float, odom frame, every cell finite

    def height_at(self, xy_odom: np.ndarray) -> np.ndarray:
        g = self.heights
        row, col, _ = g.index_of(np.asarray(xy_odom, dtype=np.float64).reshape(-1, 2))
        row = np.clip(row, 0, g.rows - 1)
        col = np.clip(col, 0, g.cols - 1)
        return g.data[row, col].astype(np.float64)


@dataclass(frozen=True)
class GroundConfig:
    """The fallback ground estimator's settings.

    Attributes:
        cell_size: coarse ground cell [m], [0.1, 5].
        max_slope: steepest ground slope accepted between neighbouring cells [rad], [0, 1.2] (0.35 ~ 20 deg).
        margin: extra border around the region of interest [m], [0, 10].
    """

    cell_size: float = 0.5
    max_slope: float = 0.35
    margin: float = 1.0

    def __post_init__(self) -> None:
        for name, lo, hi in (("cell_size", 0.1, 5.0), ("max_slope", 0.0, 1.2), ("margin", 0.0, 10.0)):
            v = getattr(self, name)
            if not (np.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{name} must be in [{lo}, {hi}], got {v}")


def estimate_ground(points_odom: np.ndarray, lo_xy, hi_xy, cfg: GroundConfig = GroundConfig(),
                    fallback_z: float | None = None, prior: Grid2D | None = None) -> GroundModel:
    """Estimate the local ground over the box ``[lo_xy, hi_xy]`` from points.

    Args:
        points_odom: [N, 3] float, odom frame [m] (a LiDAR scan, Gaussian means, or both).
        lo_xy, hi_xy: (x, y) corners of the region of interest, odom frame [m].
        cfg: the estimator's settings.
        fallback_z: ground height used when no point falls in the box; if None, the lowest of all
            points (or 0 with no points at all).
        prior: an earlier estimate (odom, any lattice, NaN unknown): cells without points of their
            own take its height before the nearest-cell fill (ground seen by earlier scans, e.g.
            the LiDAR's blind ring around the robot).
    Returns:
        A :class:`GridGround` (or :class:`FlatGround` when there is nothing to go on).
    """
    pts = np.asarray(points_odom, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo = np.asarray(lo_xy, dtype=np.float64) - cfg.margin
    hi = np.asarray(hi_xy, dtype=np.float64) + cfg.margin
    grid = Grid2D.centred((lo + hi) / 2.0, hi[0] - lo[0], hi[1] - lo[1], cfg.cell_size, fill=np.inf,
                          dtype=np.float64)
    row, col, inside = grid.index_of(pts[:, :2])
    prior_h = None
    if prior is not None:
        X, Y = grid.cell_centres()
        prior_h = prior.sample(np.stack([X.ravel(), Y.ravel()], axis=1)).reshape(grid.shape)
        prior_h = np.where(np.isfinite(prior_h), prior_h, np.inf)
    if not np.any(inside) and (prior_h is None or not np.isfinite(prior_h).any()):
        z = fallback_z if fallback_z is not None else (float(pts[:, 2].min()) if len(pts) else 0.0)
        return FlatGround(z)
    flat = grid.data.reshape(-1)
    np.minimum.at(flat, row[inside] * grid.cols + col[inside], pts[inside, 2])
    h = grid.data
    if prior_h is not None:
        h = np.where(np.isfinite(h), h, prior_h)
    known = np.isfinite(h)
    if not np.all(known):
        # Fill every empty cell from its nearest observed cell.
        _, (ri, ci) = ndimage.distance_transform_edt(~known, return_indices=True)
        h = h[ri, ci]
    # Slope bound: no cell may sit higher than a neighbour plus the allowed rise (a few passes let a
    # low cell pull down a raised plateau of up to that many cells, e.g. a bush with no ground hits).
    rise = np.tan(cfg.max_slope) * cfg.cell_size * np.sqrt(2.0)
    for _ in range(4):
        h = np.minimum(h, ndimage.minimum_filter(h, size=3, mode="nearest") + rise)
    return GridGround(Grid2D(h, grid.origin, grid.resolution))
