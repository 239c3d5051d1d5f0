"""Cost-aware global guide path on the costmap.

Dijkstra (A* with a zero heuristic) from the robot over an 8-connected grid, run by scipy's
compiled ``csgraph.dijkstra``; an edge costs ``length * w`` with ``w`` the mean of its two cells'
weights ``1 + cost_penalty * cost / 252 + near_collision_penalty * near``, where ``near`` marks the
cells at which every orientation of the robot's footprint touches a near-collision cost (what the
MPPI cost critic charges ``critical_cost`` for; a centre-cost planner would send a long robot into
gaps it cannot pass without that penalty); inscribed and lethal cells (and unknown ones unless
allowed) are not entered. One search from the robot gives the cost to every cell, so a goal
beyond the map or unreachable is handled by ending at the reachable cell that minimises
``distance_to_goal + 0.5 * cost_to_come`` (for a goal beyond the map border: a border cell toward
it). The path is read from the predecessor tree by pointer doubling (vectorised), then
straightened as Theta* would:
from each vertex, jump to the furthest later path cell in line of sight whose straight segment
costs no more than the grid path it replaces (all candidates checked at once), which removes the
8-connected grid's zig-zag (up to 8 % extra length) without cutting through costlier cells.

The search runs on a grid ``downsample`` times coarser than the costmap (costs max-pooled, so
lethal cells survive): 10 cm cells by default on a 5 cm costmap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from splatblox_ros.core.costmap import INSCRIBED, LETHAL, UNKNOWN
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi.config import PlannerConfig
from splatblox_ros.core.mppi.path import path_length

_PARTIAL_COST_WEIGHT = 0.5  # trade-off for partial paths: distance left vs cost so far
_NEIGHBOURS = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])  # (drow, dcol)


@dataclass
class PlanResult:
    """A guide path.

    Attributes:
        path: [P, 2] float64 (costmap frame), robot first.
        reaches_goal: the path ends at the goal (else at the best reachable cell toward it).
        remaining: [m] path length plus the straight distance from its end to the goal.
        reason: why the path stops short of the goal ("", "goal off the map", "goal unreachable").
        planning_ms: [ms] time spent.
    """

    path: np.ndarray
    reaches_goal: bool
    remaining: float
    reason: str
    planning_ms: float = 0.0


def max_pool(costs: np.ndarray, f: int, fill: int) -> np.ndarray:
    """uint8 max-pooling by ``f`` (pads with ``fill`` to a multiple of ``f``); unknown (255) cells
    only win when the block has nothing else ≥ the other cells (they are mapped before pooling)."""
    if f == 1:
        return costs
    r, c = costs.shape
    pr, pc = (-r) % f, (-c) % f
    p = np.pad(costs, ((0, pr), (0, pc)), constant_values=fill)
    return p.reshape((r + pr) // f, f, (c + pc) // f, f).max(axis=(1, 3))


class GuidePlanner:
    """Plans on the latest costmap. ``set_costmap`` once per update (cheap: the graph is built
    lazily by the next ``plan``), then ``plan``."""

    def __init__(self, cfg: PlannerConfig) -> None:
        self.cfg = cfg
        self.grid: Grid2D | None = None  # the coarse planning grid (uint8 effective costs)
        self._shape = None
        self._graph = None

    def set_costmap(self, costmap: Grid2D, near_collision: np.ndarray | None = None) -> None:
        """Costmap: Grid2D of uint8 Nav2 costs; ``near_collision``: optional [rows, cols] bool, the
        cells where every footprint orientation touches a near-collision cost (see the module)."""
        cfg = self.cfg
        c = costmap.data
        if c.dtype != np.uint8:
            raise ValueError(f"costmap must hold uint8 Nav2 costs, got {c.dtype}")
        if near_collision is not None and np.shape(near_collision) != c.shape:
            raise ValueError(f"near_collision must have the costmap's shape {c.shape}, got {np.shape(near_collision)}")
        unk = np.uint8(cfg.unknown_cost if cfg.allow_unknown else LETHAL)
        eff = np.where(c == UNKNOWN, unk, c).astype(np.uint8)
        f = cfg.downsample
        coarse = max_pool(eff, f, int(unk))
        self._weight = 1.0 + np.float32(cfg.cost_penalty / 252.0) * coarse.ravel().astype(np.float32)
        if near_collision is not None and cfg.near_collision_penalty > 0:
            near = max_pool(np.asarray(near_collision, np.uint8), f, 0).ravel()
            self._weight += np.float32(cfg.near_collision_penalty) * near
        res = costmap.resolution * f
        origin = (costmap.origin[0] + 0.5 * (f - 1) * costmap.resolution, costmap.origin[1] + 0.5 * (f - 1) * costmap.resolution)
        self.grid = Grid2D(coarse, origin, res)
        if self._shape != coarse.shape:
            self._build_structure(coarse.shape)
        self._graph = None

    def _build_structure(self, shape: tuple[int, int]) -> None:
        rows, cols = shape
        r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        nr = r.ravel()[:, None] + _NEIGHBOURS[None, :, 0]  # [N, 8]
        nc = c.ravel()[:, None] + _NEIGHBOURS[None, :, 1]
        self._inside = (nr >= 0) & (nr < rows) & (nc >= 0) & (nc < cols)
        self._nbr = np.where(self._inside, nr * cols + nc, 0).astype(np.int32)  # [N, 8]
        self._step = np.hypot(_NEIGHBOURS[:, 0], _NEIGHBOURS[:, 1]).astype(np.float32)  # [8] cells
        self._shape = shape

    def _build_graph(self) -> None:
        """CSR graph over passable cells (cost < inscribed); edge weights as the module says."""
        g = self.grid
        n = g.rows * g.cols
        self._passable = g.data.ravel() < INSCRIBED
        valid = self._inside & self._passable[self._nbr] & self._passable[:, None]  # [N, 8]
        flat = np.flatnonzero(valid)
        src, k = np.divmod(flat, 8)
        dst = self._nbr.ravel()[flat]
        w = self._step[k] * np.float32(0.5 * g.resolution) * (self._weight[src] + self._weight[dst])
        indptr = np.concatenate([[0], np.cumsum(valid.sum(axis=1))]).astype(np.int64)
        self._graph = csr_matrix((w.astype(np.float64), dst, indptr), shape=(n, n))

    def plan(self, start_xy, goal_xy) -> PlanResult:
        """Guide path from ``start_xy`` to ``goal_xy`` (costmap frame, metres).

        A robot whose cell is not passable (inside an inscribed band) starts from every passable
        cell within ``start_escape_radius`` (multi-source search; the path then begins with the
        step out of the band).
        """
        import time  # noqa: PLC0415

        t0 = time.perf_counter()
        if self.grid is None:
            raise RuntimeError("GuidePlanner.plan called before set_costmap")
        if self._graph is None:
            self._build_graph()
        g = self.grid
        rows, cols = g.shape
        start_xy = np.asarray(start_xy, np.float64).reshape(2)
        goal_xy = np.asarray(goal_xy, np.float64).reshape(2)
        sr, sc, _ = g.index_of(start_xy[None])
        sr, sc = int(np.clip(sr[0], 0, rows - 1)), int(np.clip(sc[0], 0, cols - 1))
        start = sr * cols + sc
        xs, ys = g.xs(), g.ys()
        sources = np.array([start])
        if not self._passable[start]:
            rad = max(self.cfg.start_escape_radius, g.resolution)
            h = int(np.ceil(rad / g.resolution))
            r0, r1, c0, c1 = max(sr - h, 0), min(sr + h + 1, rows), max(sc - h, 0), min(sc + h + 1, cols)
            rr, cc = np.meshgrid(np.arange(r0, r1), np.arange(c0, c1), indexing="ij")
            near = np.hypot(xs[cc] - start_xy[0], ys[rr] - start_xy[1]) <= rad
            cand = (rr * cols + cc)[near]
            cand = cand[self._passable[cand]]
            if len(cand):
                sources = cand
        dist, pred, src_of = dijkstra(self._graph, directed=True, indices=sources, return_predecessors=True,
                                      min_only=True)
        reach = np.isfinite(dist)
        gr, gc, g_in = g.index_of(goal_xy[None])
        goal = int(gr[0]) * cols + int(gc[0]) if g_in[0] else -1
        if goal >= 0 and reach[goal]:
            target, reaches, reason = goal, True, ""
        else:
            # Best reachable cell toward the goal: straight distance left plus half the cost so far
            # (the closest reachable cell to the goal unless it needs a long detour).
            X, Y = np.meshgrid(xs, ys)
            h = np.hypot(X - goal_xy[0], Y - goal_xy[1]).ravel()
            score = np.where(reach, h + _PARTIAL_COST_WEIGHT * dist, np.inf)
            target = int(np.argmin(score))
            reaches = False
            reason = "goal off the map" if goal < 0 else "goal unreachable"
        root = int(src_of[target]) if src_of[target] >= 0 else start
        cells = self._chain(pred, root, target)
        if self.cfg.any_angle and len(cells) > 2:
            cells = self._line_of_sight(cells, dist)
        rr, cc = np.divmod(cells, cols)
        pts = np.stack([g.origin[0] + cc * g.resolution, g.origin[1] + rr * g.resolution], axis=1)
        if root == start:
            pts[0] = start_xy
        else:
            pts = np.vstack([start_xy[None], pts])
        if reaches:
            pts[-1] = goal_xy
        if len(pts) == 1:
            pts = np.vstack([pts, goal_xy if reaches else pts])
        pts = self._smooth(pts)
        remaining = path_length(pts) + (0.0 if reaches else float(np.hypot(*(goal_xy - pts[-1]))))
        return PlanResult(pts, reaches, remaining, reason, (time.perf_counter() - t0) * 1e3)

    @staticmethod
    def _chain(pred: np.ndarray, start: int, target: int) -> np.ndarray:
        """Cells from ``start`` to ``target`` along the predecessor tree, by pointer doubling:
        with ``jump = pred^m`` and ``chain = [t, pred(t), ..., pred^(m-1)(t)]``, ``jump[chain]`` is the
        next m ancestors; log2(path length) rounds of vectorised gathers."""
        p = pred.astype(np.int64)
        p[p < 0] = start  # roots and unreached cells point at the start
        p[start] = start
        chain = np.array([target], np.int64)
        jump = p
        while chain[-1] != start:
            chain = np.concatenate([chain, jump[chain]])
            jump = jump[jump]
        first = int(np.argmax(chain == start))
        return chain[: first + 1][::-1]

    def _line_of_sight(self, cells: np.ndarray, dist: np.ndarray, lookahead: int = 80) -> np.ndarray:
        """Vertices of the straightened path (a subset of ``cells``, both ends kept). One pass per
        output vertex; each pass tests up to ``lookahead`` candidate cells with one vectorised
        sampling of every candidate segment."""
        g = self.grid
        cols = g.cols
        passable, weight = self._passable, self._weight
        rr, cc = np.divmod(cells, cols)
        out = [0]
        i, n = 0, len(cells)
        n_s = 2 * lookahead + 2  # samples per segment: >= 2 per cell of the longest candidate
        u = (np.arange(n_s) + 0.5) / n_s  # [S]
        while i < n - 1:  # once per output vertex
            j = np.arange(i + 1, min(i + 1 + lookahead, n))  # [J] candidates
            sr = rr[i] + (rr[j, None] - rr[i]) * u[None]  # [J, S] sample rows (cells)
            sc = cc[i] + (cc[j, None] - cc[i]) * u[None]
            flat = np.rint(sr).astype(np.int64) * cols + np.rint(sc).astype(np.int64)
            free = passable[flat].all(axis=1)
            seg_len = np.hypot(rr[j] - rr[i], cc[j] - cc[i]) * g.resolution  # [J]
            seg_cost = seg_len * weight[flat].mean(axis=1)
            ok = free & (seg_cost <= (dist[cells[j]] - dist[cells[i]]) * (1.0 + 1e-6) + 1e-9)
            ok[0] = True  # the next grid cell is always reachable
            i = int(j[np.flatnonzero(ok)[-1]])
            out.append(i)
        return cells[np.array(out)]

    def _smooth(self, pts: np.ndarray) -> np.ndarray:
        """Moving average over ``smoothing_window`` metres, end points kept."""
        if self.grid is None or len(pts) < 3 or self.cfg.smoothing_window <= 0:
            return pts
        k = int(round(self.cfg.smoothing_window / self.grid.resolution))
        if k < 2:
            return pts
        k = k | 1
        pad = k // 2
        ker = np.ones(k) / k
        out = pts.copy()
        for d in range(2):  # the two coordinates
            padded = np.concatenate([np.full(pad, pts[0, d]), pts[:, d], np.full(pad, pts[-1, d])])
            out[:, d] = np.convolve(padded, ker, mode="valid")
        out[0], out[-1] = pts[0], pts[-1]
        return out
