"""The guide path as the critics see it: points at uniform spacing plus lookup fields.

Distances from any point to the path and the index of the nearest path point come from one
Euclidean distance transform on a grid over the costmap (computed when the path changes), so a
critic scores all rollout points with one gather instead of a points-by-path distance matrix.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

from splatblox_ros.core.grid import Grid2D


def resample_path(path_xy: np.ndarray, spacing: float) -> np.ndarray:
    """Points [P, 2] at uniform arc-length ``spacing`` [m] along the polyline ``path_xy`` [N, 2]
    (first and last points kept)."""
    path_xy = np.asarray(path_xy, np.float64)
    if len(path_xy) < 2:
        return path_xy.copy()
    seg = np.hypot(*np.diff(path_xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return path_xy[:1].copy()
    n = max(int(np.ceil(s[-1] / spacing)), 1)
    q = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(q, s, path_xy[:, 0]), np.interp(q, s, path_xy[:, 1])], axis=1)


def path_length(path_xy: np.ndarray) -> float:
    """Polyline length [m] of ``path_xy`` [N, 2]."""
    if len(path_xy) < 2:
        return 0.0
    return float(np.hypot(*np.diff(np.asarray(path_xy, np.float64), axis=0).T).sum())


class PathView:
    """A guide path [P, 2] (costmap frame) at ``spacing`` with distance / nearest-index fields.

    Args:
        path_xy: [N, 2] polyline, robot first, goal (or the best reachable point) last.
        spacing: [m] resampling step (the costmap resolution, so Nav2's point offsets keep their
            meaning).
        field_grid: the grid the fields cover (the planning grid: the costmap's extent).
    """

    def __init__(self, path_xy: np.ndarray, spacing: float, field_grid: Grid2D) -> None:
        self.points = resample_path(path_xy, spacing).astype(np.float32)  # [P, 2]
        self.spacing = float(spacing)
        p = len(self.points)
        seg = np.hypot(*np.diff(self.points.astype(np.float64), axis=0).T) if p > 1 else np.zeros(0)
        self.arc = np.concatenate([[0.0], np.cumsum(seg)]).astype(np.float32)  # [P] arc length [m]
        res = float(field_grid.resolution)
        rows, cols = field_grid.shape
        # Padded by one ring so off-grid points clip onto cells whose distance is still right.
        self._res = res
        self._rows, self._cols = rows + 2, cols + 2
        self._ox = np.float32(field_grid.origin[0] - 1.5 * res)
        self._oy = np.float32(field_grid.origin[1] - 1.5 * res)
        self._inv = np.float32(1.0 / res)
        col = np.clip(np.floor((self.points[:, 0] - self._ox) * self._inv), 0, self._cols - 1).astype(np.int64)
        row = np.clip(np.floor((self.points[:, 1] - self._oy) * self._inv), 0, self._rows - 1).astype(np.int64)
        flat = row * self._cols + col
        owner = np.full(self._rows * self._cols, -1, np.int64)
        np.maximum.at(owner, flat, np.arange(p))  # the furthest path point in each cell
        mask = owner.reshape(self._rows, self._cols) >= 0
        dist, (ir, ic) = distance_transform_edt(~mask, return_indices=True)
        self._dist = (dist * res).astype(np.float32).ravel()  # [m] to the nearest path cell
        self._nearest = owner.reshape(self._rows, self._cols)[ir, ic].astype(np.int32).ravel()  # path index

    def __len__(self) -> int:
        return len(self.points)

    @property
    def length(self) -> float:
        return float(self.arc[-1]) if len(self.arc) else 0.0

    def _flat(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        col = (np.asarray(x, np.float32) - self._ox) * self._inv
        row = (np.asarray(y, np.float32) - self._oy) * self._inv
        col = np.clip(col, 0, self._cols - 1)
        row = np.clip(row, 0, self._rows - 1)
        return row.astype(np.int32) * np.int32(self._cols) + col.astype(np.int32)

    def distance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """[m] distance from points (any shape) to the path (grid-resolution accurate)."""
        return self._dist.take(self._flat(x, y))

    def nearest_index(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Index [int32] of the path point nearest to each point."""
        return self._nearest.take(self._flat(x, y))
