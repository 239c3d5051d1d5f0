"""The rolling global costmap the guide path is planned on (Nav2's global costmap, ROS-free).

A square uint8 grid of Nav2 costs (255 unknown) at ``GlobalCostmapConfig.resolution``, plus a
boolean near-collision layer (the cells where every footprint orientation touches the cost
critic's near-collision cost, see ``planner``). Each incoming local costmap is written where it
observed the world: a global cell takes the maximum of the local cells that fall in it and are
known (so an obstacle is marked, a cleared cell is cleared); a global cell all of whose local
cells are unknown keeps what it held. The map moves by whole cells (the overlap is kept) when the
local window, or the mission's final goal where both fit, would come closer than
``recentre_margin`` to its border, by as little as that needs (what lies behind is kept longest). A costmap stamped before the previous one (a bag loop, a
simulator reset) clears the map first, as the other time-keyed state of the stack does.

Writing is block max-pooling when the global cell is a whole number of local cells (every lethal
cell survives), else each global cell inside the local window samples the local cell at its
centre. Both are a few vectorised array operations on the local window (no loop over cells).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.costmap import UNKNOWN
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi.config import GlobalCostmapConfig
from splatblox_ros.core.mppi.planner import strided_max


@dataclass
class UpdateStats:
    """What one ``update`` did.

    Attributes:
        reset: the map was cleared first (the stamp went back in time).
        moved: the map was recentred (by whole cells; the overlap kept).
        written: global cells the local map observed (overwritten).
    """

    reset: bool = False
    moved: bool = False
    written: int = 0


def _bounds(grid: Grid2D) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) [m] of a grid's cell edges."""
    h = 0.5 * grid.resolution
    return (grid.origin[0] - h, grid.origin[0] + (grid.cols - 0.5) * grid.resolution,
            grid.origin[1] - h, grid.origin[1] + (grid.rows - 0.5) * grid.resolution)


class GlobalCostmap:
    """A rolling global costmap fed with local costmaps (see the module)."""

    def __init__(self, cfg: GlobalCostmapConfig) -> None:
        self.cfg = cfg
        self.n = int(round(cfg.size / cfg.resolution))  # cells per side
        self.grid: Grid2D | None = None  # uint8 Nav2 costs [n, n], 255 unknown
        self.near: np.ndarray | None = None  # [n, n] bool near-collision layer
        self.stamp_ns: int | None = None
        self.resets = 0
        self.moves = 0
        self.version = 0  # counts updates (a planner replans on a newer version)

    def reset(self) -> None:
        """Forget everything (the next update allocates a fresh, unknown map)."""
        self.grid = None
        self.near = None
        self.stamp_ns = None

    # ------------------------------------------------------------------------------ geometry
    def _origin_for(self, centre_xy) -> tuple[float, float]:
        """Origin (centre of cell (0, 0)) of a map centred on ``centre_xy``, on the global lattice
        (cell edges at whole multiples of the resolution, so moves shift by whole cells)."""
        r = self.cfg.resolution
        o = np.floor(np.asarray(centre_xy, np.float64) / r - self.n / 2.0) * r + 0.5 * r
        return float(o[0]), float(o[1])

    def _inside(self, lo: np.ndarray, hi: np.ndarray, margin: float) -> bool:
        b = _bounds(self.grid)
        return bool(lo[0] >= b[0] + margin and hi[0] <= b[1] - margin and lo[1] >= b[2] + margin and hi[1] <= b[3] - margin)

    def _wanted_centre(self, lo: np.ndarray, hi: np.ndarray, goal_xy) -> np.ndarray | None:
        """Centre that keeps the window [lo, hi] (and the goal, where both fit) ``recentre_margin``
        inside the border with the smallest move (so the most of what lies behind is kept), or None
        when the map may stay."""
        m = self.cfg.recentre_margin
        half = 0.5 * self.cfg.size - m  # how far from the centre a kept point may lie
        if goal_xy is not None:
            g = np.asarray(goal_xy, np.float64)
            glo, ghi = np.minimum(lo, g), np.maximum(hi, g)
            if np.all(ghi - glo <= 2.0 * half):
                lo, hi = glo, ghi
        if self.grid is None:
            return 0.5 * (lo + hi)
        if self._inside(lo, hi, m):
            return None
        b = _bounds(self.grid)
        centre = np.array([0.5 * (b[0] + b[1]), 0.5 * (b[2] + b[3])])
        return np.clip(centre, hi - half, lo + half) if np.all(hi - lo <= 2.0 * half) else 0.5 * (lo + hi)

    def _move_to(self, centre_xy) -> None:
        """Re-centre by whole cells, keeping the overlap."""
        ox, oy = self._origin_for(centre_xy)
        r = self.cfg.resolution
        dc = int(round((ox - self.grid.origin[0]) / r))  # new col 0 = old col dc
        dr = int(round((oy - self.grid.origin[1]) / r))
        if dc == 0 and dr == 0:
            return
        data = np.full((self.n, self.n), UNKNOWN, np.uint8)
        near = np.zeros((self.n, self.n), bool)
        r0, r1 = max(0, -dr), min(self.n, self.n - dr)  # destination rows that have a source
        c0, c1 = max(0, -dc), min(self.n, self.n - dc)
        if r1 > r0 and c1 > c0:
            data[r0:r1, c0:c1] = self.grid.data[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
            near[r0:r1, c0:c1] = self.near[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        self.grid = Grid2D(data, (ox, oy), r)
        self.near = near
        self.moves += 1

    # ------------------------------------------------------------------------------- update
    def update(self, local: Grid2D, stamp_ns: int, near: np.ndarray | None = None, goal_xy=None) -> UpdateStats:
        """Write the local costmap ``local`` (Grid2D of uint8 Nav2 costs, the map's frame) where it
        observed the world. ``near``: optional [rows, cols] bool near-collision cells of ``local``;
        ``goal_xy``: the mission's final goal (kept on the map where it fits)."""
        if local.data.dtype != np.uint8 or local.data.ndim != 2:
            raise ValueError(f"local costmap must be a 2D grid of uint8 Nav2 costs, got {local.data.dtype} {local.data.shape}")
        if not (np.isfinite(local.resolution) and np.all(np.isfinite(local.origin))):
            raise ValueError(f"local costmap needs a finite origin and resolution, got {local.origin}, {local.resolution}")
        if near is not None and np.shape(near) != local.shape:
            raise ValueError(f"near must have the local costmap's shape {local.shape}, got {np.shape(near)}")
        stats = UpdateStats()
        stamp_ns = int(stamp_ns)
        if self.stamp_ns is not None and stamp_ns < self.stamp_ns:
            self.reset()
            self.resets += 1
            stats.reset = True
        self.stamp_ns = stamp_ns
        b = _bounds(local)
        lo, hi = np.array([b[0], b[2]]), np.array([b[1], b[3]])
        centre = self._wanted_centre(lo, hi, goal_xy)
        if self.grid is None:
            c = centre if centre is not None else 0.5 * (lo + hi)
            self.grid = Grid2D(np.full((self.n, self.n), UNKNOWN, np.uint8), self._origin_for(c), self.cfg.resolution)
            self.near = np.zeros((self.n, self.n), bool)
        elif centre is not None:
            self._move_to(centre)
            stats.moved = True
        stats.written = self._write(local, near)
        self.version += 1
        return stats

    def _write(self, local: Grid2D, near: np.ndarray | None) -> int:
        g = self.grid
        R = self.cfg.resolution
        k = R / local.resolution
        if abs(k - round(k)) < 1e-6 and round(k) >= 1:
            vals, known, nr, gr0, gc0 = self._pool(local, near, int(round(k)))
        else:
            vals, known, nr, gr0, gc0 = self._sample(local, near)
        rows, cols = vals.shape
        # clip the block of global cells [gr0, gr0 + rows) x [gc0, gc0 + cols) to the map
        a0, a1 = max(gr0, 0), min(gr0 + rows, g.rows)
        b0, b1 = max(gc0, 0), min(gc0 + cols, g.cols)
        if a1 <= a0 or b1 <= b0:
            return 0
        sl = (slice(a0 - gr0, a1 - gr0), slice(b0 - gc0, b1 - gc0))
        kn = known[sl]
        dst = g.data[a0:a1, b0:b1]
        dst[kn] = vals[sl][kn]
        dn = self.near[a0:a1, b0:b1]
        dn[kn] = nr[sl][kn]
        return int(kn.sum())

    def _pool(self, local: Grid2D, near: np.ndarray | None, k: int):
        """Block max of the known local cells, ``k`` x ``k`` local cells per global cell."""
        g = self.grid
        R = self.cfg.resolution
        # the global cell holding local cell (0, 0)'s centre, and which of its k x k sub-cells it is
        gx0 = (local.origin[0] - g.origin[0]) / R + 0.5  # [global cells] from global col 0's left edge
        gy0 = (local.origin[1] - g.origin[1]) / R + 0.5
        gc0, gr0 = int(np.floor(gx0)), int(np.floor(gy0))
        oc = int(np.floor((gx0 - gc0) * k))  # local cells before col 0 within that global cell
        orow = int(np.floor((gy0 - gr0) * k))
        rows, cols = local.shape
        pr, pc = (-(orow + rows)) % k, (-(oc + cols)) % k
        d = np.pad(local.data, ((orow, pr), (oc, pc)), constant_values=UNKNOWN)
        known = d != UNKNOWN

        def block_max(a):
            return strided_max(strided_max(a, k, 0), k, 1)

        vals = block_max(np.where(known, d, np.uint8(0)))
        bk = block_max(known)
        if near is not None:
            nr = block_max(np.pad(np.asarray(near, bool), ((orow, pr), (oc, pc))) & known)
        else:
            nr = np.zeros_like(bk)
        return vals, bk, nr, gr0, gc0

    def _sample(self, local: Grid2D, near: np.ndarray | None):
        """Each global cell inside the local window takes the local cell at its centre."""
        g = self.grid
        R = self.cfg.resolution
        b = _bounds(local)
        gc0 = int(np.ceil((b[0] - g.origin[0]) / R))  # first global col whose centre is inside
        gc1 = int(np.floor((b[1] - g.origin[0]) / R - 1e-9))
        gr0 = int(np.ceil((b[2] - g.origin[1]) / R))
        gr1 = int(np.floor((b[3] - g.origin[1]) / R - 1e-9))
        gc0, gr0 = max(gc0, 0), max(gr0, 0)  # only the map's cells (a huge local cell must not allocate more)
        gc1, gr1 = min(gc1, g.cols - 1), min(gr1, g.rows - 1)
        if gc1 < gc0 or gr1 < gr0:
            return np.zeros((0, 0), np.uint8), np.zeros((0, 0), bool), np.zeros((0, 0), bool), 0, 0
        xs = g.origin[0] + R * np.arange(gc0, gc1 + 1)
        ys = g.origin[1] + R * np.arange(gr0, gr1 + 1)
        lc = np.clip(np.floor((xs - local.origin[0]) / local.resolution + 0.5).astype(np.int64), 0, local.cols - 1)
        lr = np.clip(np.floor((ys - local.origin[1]) / local.resolution + 0.5).astype(np.int64), 0, local.rows - 1)
        vals = local.data[np.ix_(lr, lc)]
        known = vals != UNKNOWN
        nr = np.zeros_like(known) if near is None else np.asarray(near, bool)[np.ix_(lr, lc)] & known
        return vals, known, nr, gr0, gc0

    # ------------------------------------------------------------------------------- reading
    def crop(self, bounds: tuple[float, float, float, float]) -> tuple[Grid2D, np.ndarray]:
        """The map's cells inside ``bounds`` = (xmin, xmax, ymin, ymax) [m] (clipped to the map):
        a Grid2D copy of uint8 Nav2 costs and its near-collision layer."""
        g = self.grid
        if g is None:
            raise RuntimeError("GlobalCostmap.crop before the first update")
        R = g.resolution
        c0 = max(int(np.ceil((bounds[0] - g.origin[0]) / R - 1e-9)), 0)
        c1 = min(int(np.floor((bounds[1] - g.origin[0]) / R + 1e-9)) + 1, g.cols)
        r0 = max(int(np.ceil((bounds[2] - g.origin[1]) / R - 1e-9)), 0)
        r1 = min(int(np.floor((bounds[3] - g.origin[1]) / R + 1e-9)) + 1, g.rows)
        if r1 <= r0 or c1 <= c0:
            raise ValueError(f"crop {bounds} lies outside the global costmap {_bounds(g)}")
        origin = (g.origin[0] + c0 * R, g.origin[1] + r0 * R)
        return Grid2D(g.data[r0:r1, c0:c1].copy(), origin, R), self.near[r0:r1, c0:c1].copy()


__all__ = ["GlobalCostmap", "UpdateStats"]
