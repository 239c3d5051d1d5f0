"""The guide-path planner's speed-ups (issue #17's replan target) give the paths of the code they
replaced, bit for bit.

``ReferencePlanner`` / ``ReferenceCostToGo`` below are copies of ``GuidePlanner`` / ``CostToGo``
before the speed-up, kept here only as the slow, obvious twin. Inputs are costmaps the planner did
not make: random obstacle fields (Nav2 inflation, unknown blobs, random near-collision masks, random
starts and goals, also inside inscribed bands, off the map and unreachable), and the simulator's
scenarios (``splatblox_ros.sim.make_scenario``) driven the way the follower plans on them: local
windows seen by a geometric sensor written into the shipped global costmap, the coarse cost to go
and the fine window plan at points along the mission. Both planners are kept across replans, so the
new one's cached graph structure is exercised (in-place weight rewrites, shape changes). Everything
is compared with ``np.array_equal``: distances, predecessors, routes, paths.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from splatblox_ros.core.costmap import INSCRIBED, LETHAL, UNKNOWN
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi import Goal, MppiConfig, MppiController
from splatblox_ros.core.mppi.config import PlannerConfig
from splatblox_ros.core.mppi.path import path_length
from splatblox_ros.core.mppi.planner import CostToGo, GuidePlanner, PlanResult, max_pool
from splatblox_ros.core.robot import load_robot
from test.core.mppi import scenes

_PARTIAL_COST_WEIGHT = 0.5
_NEIGHBOURS = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])


# ------------------------------------------------------------------------------------ reference
@dataclass
class ReferenceCostToGo:
    """The cost from every cell of a (coarse) planning grid to the goal, from a backward search.

    Attributes:
        dist: [rows * cols + 1] cost to the goal per cell (inf: no route), the virtual source last.
        pred: [rows * cols + 1] next cell toward the goal (the virtual source at the cells joined to it).
        goal_xy: [2] the goal; reaches_goal: the routes end at it (else at the border toward it).
        reason: "" or "goal off the map".
    """

    planner: ReferencePlanner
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



class ReferencePlanner:
    """``GuidePlanner`` before the speed-up (graph rebuilt by edge-list gathers and a new
    ``csr_matrix`` per costmap, ``lut[c]``)."""

    def __init__(self, cfg: PlannerConfig) -> None:
        self.cfg = cfg
        self.grid: Grid2D | None = None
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
        lut = np.arange(256, dtype=np.uint8)
        lut[UNKNOWN] = unk
        eff = lut[c]  # unknown -> its planning cost (a table lookup: faster than where on big maps)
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
        self._graph = None

    def _build_structure(self, shape: tuple[int, int]) -> None:
        """Every 8-connected edge inside a grid of ``shape`` (cached per shape): sources, targets,
        lengths [cells] and the CSR row pointer, plus a virtual node (index rows * cols) whose row
        has a slot per border cell for ``cost_to_go``'s source edges."""
        rows, cols = shape
        n = rows * cols
        r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        nr = r.ravel()[:, None] + _NEIGHBOURS[None, :, 0]  # [N, 8]
        nc = c.ravel()[:, None] + _NEIGHBOURS[None, :, 1]
        inside = (nr >= 0) & (nr < rows) & (nc >= 0) & (nc < cols)
        edge = (r == 0) | (r == rows - 1) | (c == 0) | (c == cols - 1)
        self._ring = np.flatnonzero(edge.ravel())  # the border cells
        self._n_virtual = max(len(self._ring), 64)  # source-edge slots of the virtual node
        self._src = np.repeat(np.arange(n, dtype=np.int32), 8).reshape(-1, 8)[inside]  # [E]
        dst = (nr * cols + nc)[inside].astype(np.int32)
        self._dst = np.concatenate([dst, np.zeros(self._n_virtual, np.int32)])  # [E + V]
        step = np.hypot(_NEIGHBOURS[:, 0], _NEIGHBOURS[:, 1])  # [8] cells
        self._len = np.broadcast_to(step, inside.shape)[inside].astype(np.float64)  # [E]
        counts = np.concatenate([inside.sum(axis=1), [self._n_virtual]])
        self._indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)  # int32: no conversion copy
        self._shape = shape

    def _build_graph(self) -> None:
        """CSR graph over the cells (+ the virtual node, unconnected until ``cost_to_go``); an edge
        into or out of an impassable cell (cost >= inscribed) weighs inf, which the search never
        relaxes (cheaper than dropping those edges)."""
        g = self.grid
        n = g.rows * g.cols
        self._passable = g.data.ravel() < INSCRIBED
        w = np.where(self._passable, self._weight.astype(np.float64), np.inf)
        e = (0.5 * g.resolution) * self._len * (w[self._src] + w[self._dst[: len(self._src)]])
        data = np.concatenate([e, np.full(self._n_virtual, np.inf)])
        self._graph = csr_matrix((data, self._dst.copy(), self._indptr), shape=(n + 1, n + 1))

    @property
    def unknown_weight(self) -> float:
        """Edge cost factor of an unknown cell (also the cost per metre beyond the map)."""
        return 1.0 + self.cfg.cost_penalty / 252.0 * (self.cfg.unknown_cost if self.cfg.allow_unknown else LETHAL)

    def cost_to_go(self, goal_xy) -> ReferenceCostToGo | None:
        """Backward search from ``goal_xy`` over this planner's grid (see the module): a virtual
        source joined to the passable cells within ``max(1.5 cells, start_escape_radius)`` of the
        goal (edge: the distance times the cell's weight) or, for a goal beyond the grid, to the
        passable border cells (edge: the straight distance to the goal times the unknown weight).
        None when no cell is joined (the goal is enclosed by impassable cells at this resolution)."""
        if self.grid is None:
            raise RuntimeError("GuidePlanner.cost_to_go called before set_costmap")
        if self._graph is None:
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
        return ReferenceCostToGo(self, dist, pred, goal_xy, reaches, reason)

    def plan(self, start_xy, goal_xy, beyond: ReferenceCostToGo | None = None) -> PlanResult:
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


# --------------------------------------------------------------------------------------- checks
def assert_same_plan(new: PlanResult, ref: PlanResult) -> None:
    assert np.array_equal(new.path, ref.path)
    assert (new.reaches_goal, new.remaining, new.reason) == (ref.reaches_goal, ref.remaining, ref.reason)


def assert_same_cost_to_go(new: CostToGo | None, ref: ReferenceCostToGo | None, probes: np.ndarray) -> None:
    """Distances and predecessors everywhere, costs at ``probes`` [K, 2] and the routes from them."""
    assert (new is None) == (ref is None)
    if ref is None:
        return
    assert np.array_equal(new.dist, ref.dist) and np.array_equal(new.pred, ref.pred)
    assert (new.reaches_goal, new.reason) == (ref.reaches_goal, ref.reason)
    assert np.array_equal(new.at(probes), ref.at(probes))
    for xy in probes[np.isfinite(ref.at(probes))][:6]:
        assert np.array_equal(new.route_from(xy), ref.route_from(xy))


# --------------------------------------------------------------------------------------- inputs
def random_field(rng: np.random.Generator, shape: tuple[int, int], res: float) -> tuple[Grid2D, np.ndarray]:
    """Nav2 costs of random lethal discs and boxes with unknown blobs (255) on a grid of ``shape``
    at a random origin, and a random near-collision mask [rows, cols] (costly cells, and blobs)."""
    g = Grid2D(np.zeros(shape, np.uint8), tuple(rng.uniform(-20, 20, 2)), res)
    X, Y = g.cell_centres()
    x0, y0, sx, sy = X.min(), Y.min(), shape[1] * res, shape[0] * res
    lethal = np.zeros(shape, bool)
    for _ in range(int(rng.integers(3, 30))):
        cx, cy = x0 + rng.uniform(0, sx), y0 + rng.uniform(0, sy)
        if rng.random() < 0.5:
            lethal |= np.hypot(X - cx, Y - cy) <= rng.uniform(0.05, 0.2 * min(sx, sy))
        else:
            lethal |= (np.abs(X - cx) <= rng.uniform(0.05, 0.4 * sx)) & (np.abs(Y - cy) <= rng.uniform(0.05, 0.1 * sy))
    unknown = np.zeros(shape, bool)
    for _ in range(int(rng.integers(0, 6))):
        cx, cy = x0 + rng.uniform(0, sx), y0 + rng.uniform(0, sy)
        unknown |= np.hypot(X - cx, Y - cy) <= rng.uniform(0.05, 0.3 * min(sx, sy))
    costs = scenes.costmap_from_lethal(lethal, g, float(rng.uniform(0.15, 0.35)), unknown)
    near = (costs.data >= rng.integers(60, 250)) & (costs.data < INSCRIBED)
    for _ in range(int(rng.integers(0, 4))):
        cx, cy = x0 + rng.uniform(0, sx), y0 + rng.uniform(0, sy)
        near |= np.hypot(X - cx, Y - cy) <= rng.uniform(0.05, 0.2 * min(sx, sy))
    return costs, near


def random_config(rng: np.random.Generator) -> PlannerConfig:
    return PlannerConfig(downsample=int(rng.choice([1, 2, 3])), cost_penalty=float(rng.choice([0.0, 3.0, 7.5])),
                         near_collision_penalty=float(rng.choice([0.0, 10.0])), allow_unknown=bool(rng.random() < 0.7),
                         unknown_cost=int(rng.integers(0, 253)), any_angle=bool(rng.random() < 0.8),
                         smoothing_window=float(rng.choice([0.0, 0.0, 0.3])),
                         start_escape_radius=float(rng.choice([0.3, 0.5])))


def start_goal_pairs(rng: np.random.Generator, costs: Grid2D) -> list[tuple[np.ndarray, np.ndarray]]:
    """Random pairs on the map, starts in inscribed bands, goals in lethal cells, goals off the map."""
    X, Y = costs.cell_centres()
    xy = np.stack([X.ravel(), Y.ravel()], axis=1)
    d = costs.data.ravel()
    lo, hi = xy.min(axis=0) - costs.resolution, xy.max(axis=0) + costs.resolution

    def pick(mask):
        idx = np.flatnonzero(mask)
        return xy[rng.choice(idx)] + rng.uniform(-0.4, 0.4, 2) * costs.resolution if len(idx) else rng.uniform(lo, hi)

    off = hi + rng.uniform(1.0, 30.0, 2) * rng.choice([-1, 1], 2)
    return [(pick(d < INSCRIBED), pick(d < INSCRIBED)), (pick(d < INSCRIBED), pick(d < INSCRIBED)),
            (pick((d >= INSCRIBED) & (d < LETHAL)), pick(d < INSCRIBED)), (pick(d < INSCRIBED), pick(d == LETHAL)),
            (pick(d < INSCRIBED), off), (pick(d == UNKNOWN), pick(d < 100)), (rng.uniform(lo, hi), rng.uniform(lo, hi))]


# ---------------------------------------------------------------------------------------- tests
@pytest.mark.parametrize("seed", range(16))
def test_plans_and_costs_to_go_match_the_reference_on_random_fields(seed):
    rng = np.random.default_rng([17, seed])
    cfg = random_config(rng)
    fine_cfg = replace(cfg, downsample=1)
    new, ref = GuidePlanner(cfg), ReferencePlanner(cfg)  # kept across costmaps: the cached structure is reused
    new_fine, ref_fine = GuidePlanner(fine_cfg), ReferencePlanner(fine_cfg)
    res = float(rng.choice([0.05, 0.1]))
    a = (int(rng.integers(40, 160)), int(rng.integers(40, 160)))
    for shape in (a, a, (int(rng.integers(30, 120)), int(rng.integers(30, 120))), a):  # same shape, another, back
        costs, near = random_field(rng, shape, res)
        near = near if rng.random() < 0.8 else None
        for p in (new, ref, new_fine, ref_fine):
            p.set_costmap(costs, near)
        assert np.array_equal(new.grid.data, ref.grid.data)
        for start, goal in start_goal_pairs(rng, costs):
            assert_same_plan(new.plan(start, goal), ref.plan(start, goal))
            ctg_new, ctg_ref = new.cost_to_go(goal), ref.cost_to_go(goal)
            probes = np.vstack([start_goal_pairs(rng, costs)[k][0] for k in range(3)] + [start[None]])
            assert_same_cost_to_go(ctg_new, ctg_ref, probes)
            if ctg_ref is not None:  # the fine search continuing along the coarse route
                assert_same_plan(new_fine.plan(start, goal, ctg_new), ref_fine.plan(start, goal, ctg_ref))


SIM_CASES = [("S1", 3, "jackal"), ("S3", 1, "ghost"), ("L1", 0, "jackal"), ("L2", 2, "ghost")]


@pytest.mark.parametrize("name,seed,robot_name", SIM_CASES)
def test_global_replans_match_the_reference_on_simulator_scenarios(name, seed, robot_name):
    """The follower's full replan (coarse cost to go over the shipped global costmap + fine plan on
    the local window) along the mission of a simulator scenario, against the reference planners."""
    from splatblox_ros.sim.scenarios import make_scenario  # noqa: PLC0415

    robot = load_robot(robot_name)
    sc = make_scenario(name, seed, robot)
    costs = scenes.world_costmap(sc.world, robot)  # 5 cm, rigid objects inflated
    ctrl = MppiController(MppiConfig(robot=robot.name), robot)  # shipped: the global costmap on
    gcfg = ctrl.cfg.global_costmap
    ref_coarse = ReferencePlanner(replace(ctrl.cfg.planner, downsample=gcfg.coarse_factor))
    ref_fine = ReferencePlanner(replace(ctrl.cfg.planner, downsample=1))
    goal = np.asarray(sc.goal[:2], np.float64)
    route = np.vstack([sc.start[:2], sc.waypoints])
    seg = np.hypot(*np.diff(route, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    rng = np.random.default_rng(seed)
    for k, s in enumerate(np.arange(0.0, arc[-1], 4.0)):  # every 4 m along the mission, off the line a little
        xy = np.array([np.interp(s, arc, route[:, 0]), np.interp(s, arc, route[:, 1])]) + rng.uniform(-1.0, 1.0, 2)
        if k == 2:  # before: no mission (the goal may lie off the map); then the map keeps the goal on it
            ctrl.set_goal(Goal(float(goal[0]), float(goal[1])))
        window = scenes.observed_window(costs, xy)
        ctrl.set_costmap(window, k)
        plan = ctrl.plan_route(xy, goal, full=True)
        gm = ctrl.global_map
        h = 0.5 * window.resolution
        bounds = (window.origin[0] - h, window.origin[0] + (window.cols - 0.5) * window.resolution,
                  window.origin[1] - h, window.origin[1] + (window.rows - 0.5) * window.resolution)
        ref_fine.set_costmap(*gm.crop(bounds))
        ref_coarse.set_costmap(gm.grid, gm.near)
        ctg_ref = ref_coarse.cost_to_go(goal)
        probes = np.vstack([xy, xy + rng.uniform(-10, 10, (5, 2))])
        assert_same_cost_to_go(ctrl._ctg, ctg_ref, probes)
        assert_same_plan(plan, ref_fine.plan(xy, goal, ctg_ref))
