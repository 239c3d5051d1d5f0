"""Synthetic costmaps for the MPPI tests (Nav2 costs from exact distances, as the fusion node makes them)."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

from splatblox_ros.core.costmap import LETHAL, InflationConfig, costs_from_distance
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi.costmap_view import points_in_convex_polygon


def costmap_from_lethal(lethal: np.ndarray, grid: Grid2D, inscribed: float, unknown: np.ndarray | None = None) -> Grid2D:
    """uint8 Nav2 costs for a lethal mask [rows, cols] laid out as ``grid``."""
    if lethal.any():
        d = distance_transform_edt(~lethal) * grid.resolution
    else:
        d = np.full(lethal.shape, 1e3)
    d = np.where(lethal, 0.0, d).astype(np.float32)
    if unknown is not None:
        d = np.where(unknown, np.nan, d)
    costs = costs_from_distance(d, InflationConfig(0.8, inscribed, 3.0))
    return Grid2D(costs, grid.origin, grid.resolution)


def empty(size=(20.0, 8.0), res=0.05, centre=(0.0, 0.0)) -> Grid2D:
    g = Grid2D.centred(centre, size[0], size[1], res, fill=0, dtype=np.uint8)
    return g


def corridor(width: float, inscribed: float, length: float = 4.0, res: float = 0.05) -> Grid2D:
    """Walls of lethal cells for |x| <= length/2, |y| > width/2 (the only way through is the corridor)."""
    g = Grid2D.centred((0.0, 0.0), 12.0, 8.0, res, fill=0, dtype=np.uint8)
    X, Y = g.cell_centres()
    lethal = (np.abs(X) <= length / 2) & (np.abs(Y) > width / 2)
    return costmap_from_lethal(lethal, g, inscribed)


def boxed_goal(goal=(3.0, 0.0), half=0.8, wall=0.15, inscribed=0.25) -> Grid2D:
    """A closed square wall around ``goal``: the goal cell is free but unreachable."""
    g = Grid2D.centred((0.0, 0.0), 12.0, 8.0, 0.05, fill=0, dtype=np.uint8)
    X, Y = g.cell_centres()
    m = np.maximum(np.abs(X - goal[0]), np.abs(Y - goal[1]))
    lethal = (m >= half) & (m <= half + wall)
    return costmap_from_lethal(lethal, g, inscribed)


def footprint_cells(grid: Grid2D, polygon: np.ndarray, pose) -> np.ndarray:
    """Values of the cells whose centre lies inside the footprint polygon [M, 2] at pose (x, y, yaw)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    poly = polygon @ np.array([[c, s], [-s, c]]) + np.asarray(pose[:2])[None]
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    X, Y = grid.cell_centres()
    box = (X >= lo[0] - grid.resolution) & (X <= hi[0] + grid.resolution) & (Y >= lo[1] - grid.resolution) & (Y <= hi[1] + grid.resolution)
    pts = np.stack([X[box], Y[box]], axis=1)
    inside = points_in_convex_polygon(pts, poly)
    return grid.data[box][inside]


def touches_lethal(grid: Grid2D, polygon: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """[N] bool: a footprint cell is lethal at each pose."""
    return np.array([bool((footprint_cells(grid, polygon, p) == LETHAL).any()) for p in poses])
