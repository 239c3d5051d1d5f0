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

With a global costmap (``global_costmap``) the route is found in two parts: a search backwards
from the goal on a coarse grid over the whole global map (``cost_to_go``: the cost from every
coarse cell to the goal; a virtual source node joins the cells next to the goal, or the map's
border cells toward a goal beyond it at the unknown cell's edge cost), and the fine search above on
the local window, which ends either at the goal or at the border cell of the window minimising
``cost_to_come + cost_to_go`` and continues along the coarse route. ``path_cost`` costs any path
the way the edges do (for the guide path's hysteresis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from splatblox_ros.core.costmap import INSCRIBED, LETHAL, UNKNOWN
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi.config import PlannerConfig
from splatblox_ros.core.mppi.path import path_length, resample_path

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


@dataclass
class CostToGo:
    """The cost from every cell of a (coarse) planning grid to the goal, from a backward search.

    Attributes:
        dist: [rows * cols + 1] cost to the goal per cell (inf: no route), the virtual source last.
        pred: [rows * cols + 1] next cell toward the goal (the virtual source at the cells joined to it).
        goal_xy: [2] the goal; reaches_goal: the routes end at it (else at the border toward it).
        reason: "" or "goal off the map".
    """

    planner: GuidePlanner
    dist: np.ndarray
    pred: np.ndarray
    goal_xy: np.ndarray
    reaches_goal: bool
    reason: str

    def at(self, xy: np.ndarray) -> np.ndarray:
        """[N] cost to the goal from points [N, 2] (inf off the grid or without a route)."""
        g = self.planner.grid
        r, c, inside = g.index_of(np.asarray(xy, np.float64).reshape(-1, 2))
        out = np.full(len(r), np.inf)
        out[inside] = self.dist[r[inside] * g.cols + c[inside]]
        return out

    def route_from(self, xy) -> np.ndarray:
        """[K, 2] the route from the cell of point ``xy`` to the goal (straightened by line of
        sight; the goal last when ``reaches_goal``, else the border cell where the route leaves)."""
        p = self.planner
        g = p.grid
        r, c, _ = g.index_of(np.asarray(xy, np.float64).reshape(1, 2))
        cell = int(r[0]) * g.cols + int(c[0])
        virtual = len(self.dist) - 1
        cells = p._chain(self.pred, virtual, cell)[1:]  # goal side first, the virtual source dropped
        if p.cfg.any_angle and len(cells) > 2:
            cells = p._line_of_sight(cells, self.dist)
        rr, cc = np.divmod(cells[::-1], g.cols)
        pts = np.stack([g.origin[0] + cc * g.resolution, g.origin[1] + rr * g.resolution], axis=1)
        if self.reaches_goal:
            pts = np.vstack([pts, self.goal_xy[None]])
        return pts


def path_cost(path_xy: np.ndarray, costmap: Grid2D, near: np.ndarray | None, cfg: PlannerConfig) -> tuple[float, bool]:
    """(cost, blocked) of following the polyline ``path_xy`` [N, 2] on ``costmap`` (Grid2D of uint8
    Nav2 costs, 255 unknown; ``near``: its optional [rows, cols] bool near-collision cells), costed
    as the planner's edges: length times ``1 + cost_penalty * cost / 252 (+ near_collision_penalty)``,
    sampled every half cell; unknown and off-map samples cost ``unknown_cost``. Blocked: a sample
    farther than ``start_escape_radius`` and, when ``block_horizon`` > 0, at most ``block_horizon``
    along the path lies on an inscribed or lethal cell (or an unknown one when ``allow_unknown`` is
    false). Beyond the horizon the path is costed on its cells' costs alone: a blocking sample
    there costs as an unknown cell and no near-collision penalty applies."""
    pts = resample_path(np.asarray(path_xy, np.float64).reshape(-1, 2), 0.5 * costmap.resolution)
    if len(pts) < 2:
        return 0.0, False
    seg = np.hypot(*np.diff(pts, axis=0).T)
    r, c, inside = costmap.index_of(0.5 * (pts[:-1] + pts[1:]))
    raw = np.full(len(seg), UNKNOWN, np.uint8)
    raw[inside] = costmap.data[r[inside], c[inside]]
    eff = np.where(raw == UNKNOWN, np.uint8(cfg.unknown_cost if cfg.allow_unknown else LETHAL), raw)
    arc = np.cumsum(seg)
    blocking = (eff >= INSCRIBED) & (arc > cfg.start_escape_radius)
    far = arc > cfg.block_horizon if cfg.block_horizon > 0 else np.zeros(len(seg), bool)
    eff = np.where(blocking & far, np.uint8(cfg.unknown_cost), eff)
    blocking &= ~far
    w = 1.0 + (cfg.cost_penalty / 252.0) * eff.astype(np.float64)
    if near is not None and cfg.near_collision_penalty > 0:
        nr = np.zeros(len(seg), bool)
        nr[inside] = np.asarray(near, bool)[r[inside], c[inside]]
        w += cfg.near_collision_penalty * (nr & ~far)
    return float(np.sum(seg * w)), bool(np.any(blocking))


def strided_max(a: np.ndarray, k: int, axis: int) -> np.ndarray:
    """Maximum over consecutive groups of ``k`` along ``axis`` (its length a multiple of ``k``), as
    ``k - 1`` element-wise maxima of strided views: much faster than a reduce over a short axis."""
    sl = [slice(None)] * a.ndim
    sl[axis] = slice(0, None, k)
    out = a[tuple(sl)].copy()
    for i in range(1, k):  # k offsets within a block (a handful), each one whole-array operation
        sl[axis] = slice(i, None, k)
        np.maximum(out, a[tuple(sl)], out=out)
    return out


def max_pool(costs: np.ndarray, f: int, fill: int) -> np.ndarray:
    """uint8 max-pooling by ``f`` (pads with ``fill`` to a multiple of ``f``); unknown (255) cells
    only win when the block has nothing else ≥ the other cells (they are mapped before pooling)."""
    if f == 1:
        return costs
    r, c = costs.shape
    pr, pc = (-r) % f, (-c) % f
    p = np.pad(costs, ((0, pr), (0, pc)), constant_values=fill) if pr or pc else costs
    return strided_max(strided_max(p, f, 0), f, 1)


class GuidePlanner:
    """Plans on the latest costmap. ``set_costmap`` once per update (cheap: the graph is built
    lazily by the next ``plan``), then ``plan``."""

    def __init__(self, cfg: PlannerConfig) -> None:
        self.cfg = cfg
        self.grid: Grid2D | None = None  # the coarse planning grid (uint8 effective costs)
        self._shape = None
        self._graph = None  # the CSR graph (structure cached per grid shape)
        self._graph_stale = True  # its weights are those of an older costmap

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
        eff = c - (c == UNKNOWN).view(np.uint8) * np.uint8(UNKNOWN - unk)  # unknown -> its planning cost (uint8 arithmetic: faster than where or a table lookup)
        f = cfg.downsample
        coarse = max_pool(eff, f, int(unk))
        self._weight = 1.0 + np.float32(cfg.cost_penalty / 252.0) * coarse.ravel().astype(np.float32)
        if near_collision is not None and cfg.near_collision_penalty > 0:
            nc = np.ascontiguousarray(near_collision, bool).view(np.uint8)  # no copy
            near = max_pool(nc, f, 0).ravel()
            self._weight += np.float32(cfg.near_collision_penalty) * near
        res = costmap.resolution * f
        origin = (costmap.origin[0] + 0.5 * (f - 1) * costmap.resolution, costmap.origin[1] + 0.5 * (f - 1) * costmap.resolution)
        self.grid = Grid2D(coarse, origin, res)
        if self._shape != coarse.shape:
            self._build_structure(coarse.shape)
        self._graph_stale = True

    def _build_structure(self, shape: tuple[int, int]) -> None:
        """The CSR graph of a grid of ``shape`` (cached per shape; ``_build_graph`` only rewrites its
        weights): eight slots per cell, one per neighbour in ``_NEIGHBOURS`` order, a neighbour
        outside the grid replaced by the cell itself (a self-loop the search skips: its source is
        already settled when the row is scanned), so the row pointer is ``8 * cell`` and the weights
        are whole-array sums of shifted weight grids; plus a virtual node (index rows * cols) whose
        row has a slot per border cell for ``cost_to_go``'s source edges."""
        rows, cols = shape
        n = rows * cols
        r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        nr = r.ravel()[:, None] + _NEIGHBOURS[None, :, 0]  # [N, 8]
        nc = c.ravel()[:, None] + _NEIGHBOURS[None, :, 1]
        inside = (nr >= 0) & (nr < rows) & (nc >= 0) & (nc < cols)
        edge = (r == 0) | (r == rows - 1) | (c == 0) | (c == cols - 1)
        self._ring = np.flatnonzero(edge.ravel())  # the border cells
        self._n_virtual = max(len(self._ring), 64)  # source-edge slots of the virtual node
        dst = np.where(inside, nr * cols + nc, np.arange(n)[:, None]).astype(np.int32)  # [N, 8]
        indices = np.concatenate([dst.ravel(), np.zeros(self._n_virtual, np.int32)])  # [8 N + V]
        indptr = np.append(np.arange(0, 8 * n + 1, 8), 8 * n + self._n_virtual).astype(np.int32)  # int32: no conversion copy
        data = np.full(len(indices), np.inf)
        self._graph = csr_matrix((data, indices, indptr), shape=(n + 1, n + 1))
        self._w_pad = np.full((rows + 2, cols + 2), np.inf)  # cell weights, inf around the grid
        self._w_pair = np.empty((rows, cols))  # scratch: one direction's weight sums
        self._shape = shape

    def _build_graph(self) -> None:
        """The edge weights, in place: ``length * (w_a + w_b) / 2`` times the cell size, where an
        impassable cell (cost >= inscribed) weighs inf, so an edge into or out of it weighs inf and
        the search never relaxes it (cheaper than dropping those edges); the virtual node's row
        stays unconnected (inf) until ``cost_to_go``."""
        g = self.grid
        rows, cols = g.shape
        self._passable = g.data.ravel() < INSCRIBED
        w = self._w_pad
        w[1:-1, 1:-1] = np.where(self._passable, self._weight.astype(np.float64), np.inf).reshape(rows, cols)
        data = self._graph.data
        e = data[: 8 * rows * cols].reshape(rows, cols, 8)
        scale = (0.5 * g.resolution) * np.hypot(_NEIGHBOURS[:, 0], _NEIGHBOURS[:, 1])  # [8] length x cell size / 2
        pair = self._w_pair
        for k, (dr, dc) in enumerate(_NEIGHBOURS):  # eight whole-grid operations
            np.add(w[1:-1, 1:-1], w[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols], out=pair)  # w_a + w_b
            np.multiply(pair, scale[k], out=e[:, :, k])
        data[8 * rows * cols :] = np.inf
        self._los_weight = np.where(self._passable, self._weight, np.float32(np.nan))  # [N] float32, for _line_of_sight
        self._graph_stale = False

    @property
    def unknown_weight(self) -> float:
        """Edge cost factor of an unknown cell (also the cost per metre beyond the map)."""
        return 1.0 + self.cfg.cost_penalty / 252.0 * (self.cfg.unknown_cost if self.cfg.allow_unknown else LETHAL)

    def cost_to_go(self, goal_xy) -> CostToGo | None:
        """Backward search from ``goal_xy`` over this planner's grid (see the module): a virtual
        source joined to the passable cells within ``max(1.5 cells, start_escape_radius)`` of the
        goal (edge: the distance times the cell's weight) or, for a goal beyond the grid, to the
        passable border cells (edge: the straight distance to the goal times the unknown weight).
        None when no cell is joined (the goal is enclosed by impassable cells at this resolution)."""
        if self.grid is None:
            raise RuntimeError("GuidePlanner.cost_to_go called before set_costmap")
        if self._graph_stale:
            self._build_graph()
        g = self.grid
        n = g.rows * g.cols
        goal_xy = np.asarray(goal_xy, np.float64).reshape(2)
        gr, gc, g_in = g.index_of(goal_xy[None])
        xs, ys = g.xs(), g.ys()
        if g_in[0]:
            rad = max(1.5 * g.resolution, self.cfg.start_escape_radius)
            h = int(np.ceil(rad / g.resolution))
            r0, r1 = max(int(gr[0]) - h, 0), min(int(gr[0]) + h + 1, g.rows)
            c0, c1 = max(int(gc[0]) - h, 0), min(int(gc[0]) + h + 1, g.cols)
            rr, cc = np.meshgrid(np.arange(r0, r1), np.arange(c0, c1), indexing="ij")
            d = np.hypot(xs[cc] - goal_xy[0], ys[rr] - goal_xy[1])
            cand = (rr * g.cols + cc)[d <= rad]
            d = d[d <= rad]
            keep = self._passable[cand]
            cand, w = cand[keep], d[keep] * self._weight[cand[keep]]
            reaches, reason = True, ""
        else:
            cand = self._ring[self._passable[self._ring]]
            rr, cc = np.divmod(cand, g.cols)
            w = np.hypot(xs[cc] - goal_xy[0], ys[rr] - goal_xy[1]) * self.unknown_weight
            reaches, reason = False, "goal off the map"
        if len(cand) == 0:
            return None
        if len(cand) > self._n_virtual:  # more goal-side cells than slots: keep the cheapest
            keep = np.argsort(w)[: self._n_virtual]
            cand, w = cand[keep], w[keep]
        G, v = self._graph, self._n_virtual
        G.data[-v:] = np.inf  # the virtual node's row: its source edges, the rest unused
        G.indices[-v:] = 0
        G.data[len(G.data) - v : len(G.data) - v + len(cand)] = w
        G.indices[len(G.data) - v : len(G.data) - v + len(cand)] = cand
        dist, pred = dijkstra(G, directed=True, indices=n, return_predecessors=True)
        return CostToGo(self, dist, pred, goal_xy, reaches, reason)

    def plan(self, start_xy, goal_xy, beyond: CostToGo | None = None) -> PlanResult:
        """Guide path from ``start_xy`` to ``goal_xy`` (costmap frame, metres).

        A robot whose cell is not passable (inside an inscribed band) starts from every passable
        cell within ``start_escape_radius`` (multi-source search; the path then begins with the
        step out of the band). ``beyond``: the cost to go from outside this grid (a coarse search
        over a global costmap); the path then ends at the goal or at the border cell minimising
        ``cost_to_come + cost_to_go`` and continues along ``beyond``'s route.
        """
        import time  # noqa: PLC0415

        t0 = time.perf_counter()
        if self.grid is None:
            raise RuntimeError("GuidePlanner.plan called before set_costmap")
        if self._graph_stale:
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
        n = rows * cols
        dist, pred, src_of = dist[:n], pred[:n], src_of[:n]  # the virtual node is not entered here
        reach = np.isfinite(dist)
        gr, gc, g_in = g.index_of(goal_xy[None])
        goal = int(gr[0]) * cols + int(gc[0]) if g_in[0] else -1
        via = None  # border cell where the path continues along ``beyond``
        if beyond is not None:
            ring = self._ring
            rr, cc = np.divmod(ring, cols)
            score = dist[ring] + beyond.at(np.stack([xs[cc], ys[rr]], axis=1))
            best = int(np.argmin(score))
            goal_score = dist[goal] if goal >= 0 else np.inf
            if np.isfinite(score[best]) and score[best] < goal_score:
                via = int(ring[best])
        if via is not None:
            target, reaches, reason = via, beyond.reaches_goal, beyond.reason
        elif goal >= 0 and reach[goal]:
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
        if reaches and via is None:
            pts[-1] = goal_xy
        if len(pts) == 1:
            pts = np.vstack([pts, goal_xy if reaches and via is None else pts])
        pts = self._smooth(pts)
        if via is not None:
            pts = np.vstack([pts, beyond.route_from(pts[-1])[1:]])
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
        weight = self._los_weight  # nan on impassable cells: a segment's mean is nan, so it fails the test
        rr, cc = np.divmod(cells, cols)
        fr, fc = rr.astype(np.float64), cc.astype(np.float64)  # exact: the products below need no casts
        out = [0]
        i, n = 0, len(cells)
        n_s = 2 * lookahead + 2  # samples per segment: >= 2 per cell of the longest candidate
        u = (np.arange(n_s) + 0.5) / n_s  # [S]
        m = min(lookahead, n - 1)
        sr, sc = np.empty((m, n_s)), np.empty((m, n_s))  # [J, S] sample rows and cols (cells), reused by every pass
        w = np.empty((m, n_s), weight.dtype)
        while i < n - 1:  # once per output vertex
            j = np.arange(i + 1, min(i + 1 + lookahead, n))  # [J] candidates
            r, c, wj = sr[: len(j)], sc[: len(j)], w[: len(j)]
            np.multiply((fr[j] - fr[i])[:, None], u[None], out=r)
            r += fr[i]
            np.multiply((fc[j] - fc[i])[:, None], u[None], out=c)
            c += fc[i]
            np.rint(r, out=r)
            np.rint(c, out=c)
            r *= cols
            r += c  # the sampled cells' flat indices: whole numbers, exact in float64
            np.take(weight, r.astype(np.intp), out=wj)
            seg_len = np.hypot(rr[j] - rr[i], cc[j] - cc[i]) * g.resolution  # [J]
            seg_cost = seg_len * wj.mean(axis=1)  # nan when a sample is impassable (nan <= x is false)
            ok = seg_cost <= (dist[cells[j]] - dist[cells[i]]) * (1.0 + 1e-6) + 1e-9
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
