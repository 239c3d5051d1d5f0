"""Grid shortest paths on the ground-truth traversability grid.

Used to check the scenario design (the safe route crosses pliable vegetation, a geometry-only
route detours or does not exist) and to script smooth drives for bags. Dijkstra on an 8-connected
grid (scipy's csgraph); free space is the cells farther than a clearance from obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from splatblox_ros.core.grid import Grid2D


@dataclass(frozen=True)
class Route:
    """A grid route. ``path``: [K, 2] world xy [m] (start to goal); ``length``: [m]; ``cells``: [K, 2] (row, col)."""

    path: np.ndarray
    length: float
    cells: np.ndarray


def free_space(trav: Grid2D, obstacle_codes: tuple[int, ...], clearance: float) -> np.ndarray:
    """[rows, cols] bool: cells at least ``clearance`` metres from every cell whose code is in
    ``obstacle_codes``, and inside the grid by the same margin."""
    obst = np.isin(trav.data, obstacle_codes)
    dist = ndimage.distance_transform_edt(~obst) * trav.resolution
    free = dist > clearance
    m = int(np.ceil(clearance / trav.resolution))
    if m > 0:
        free[:m], free[-m:], free[:, :m], free[:, -m:] = False, False, False, False
    return free


def shortest_route(free: np.ndarray, grid: Grid2D, start_xy, goal_xy) -> Route | None:
    """Shortest 8-connected route through ``free`` cells from ``start_xy`` to ``goal_xy`` (world
    metres), or None when the goal is unreachable (or either end is not free)."""
    rows, cols = free.shape
    (rs, cs, ins), (rg, cg, ing) = grid.index_of(np.array([start_xy])), grid.index_of(np.array([goal_xy]))
    if not (ins[0] and ing[0]) or not free[rs[0], cs[0]] or not free[rg[0], cg[0]]:
        return None
    idx = np.arange(rows * cols).reshape(rows, cols)
    src, dst, w = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):  # 4 of the 8 neighbours; the graph is undirected
        r0, r1 = max(0, -dr), rows - max(0, dr)
        c0, c1 = max(0, -dc), cols - max(0, dc)
        a = free[r0:r1, c0:c1] & free[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        src.append(idx[r0:r1, c0:c1][a])
        dst.append(idx[r0 + dr : r1 + dr, c0 + dc : c1 + dc][a])
        w.append(np.full(int(a.sum()), np.hypot(dr, dc) * grid.resolution))
    src, dst, w = np.concatenate(src), np.concatenate(dst), np.concatenate(w)
    g = coo_matrix((w, (src, dst)), shape=(rows * cols, rows * cols)).tocsr()
    s, t = int(idx[rs[0], cs[0]]), int(idx[rg[0], cg[0]])
    dist, pred = dijkstra(g, directed=False, indices=s, return_predecessors=True)
    if not np.isfinite(dist[t]):
        return None
    chain = [t]
    while chain[-1] != s:  # walk the predecessor chain (the route's length in cells)
        chain.append(int(pred[chain[-1]]))
    cells = np.array(chain[::-1])
    rc = np.stack([cells // cols, cells % cols], 1)
    xy = np.stack([grid.origin[0] + rc[:, 1] * grid.resolution, grid.origin[1] + rc[:, 0] * grid.resolution], 1)
    return Route(xy, float(dist[t]), rc)


def smooth_path(path: np.ndarray, window: float = 1.0, spacing: float = 0.1) -> np.ndarray:
    """Resample ``path`` [K, 2] every ``spacing`` metres and smooth it with a moving average over
    ``window`` metres (the ends stay fixed)."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return path[:1].copy()
    su = np.linspace(0, s[-1], max(2, int(np.ceil(s[-1] / spacing)) + 1))
    p = np.stack([np.interp(su, s, path[:, 0]), np.interp(su, s, path[:, 1])], 1)
    k = max(1, int(round(window / spacing)) // 2)
    pad = np.concatenate([np.repeat(p[:1], k, 0), p, np.repeat(p[-1:], k, 0)])
    kern = np.ones(2 * k + 1) / (2 * k + 1)
    out = np.stack([np.convolve(pad[:, 0], kern, "valid"), np.convolve(pad[:, 1], kern, "valid")], 1)
    out[0], out[-1] = p[0], p[-1]
    return out


def path_length(path: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
