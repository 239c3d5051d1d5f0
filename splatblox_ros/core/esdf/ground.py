"""Robust local ground height from one LiDAR scan, for uneven and sloped terrain.

A flat ground plane fails on hills, ditches and banks, so the ground is a height field on a
coarse lattice (``GroundConfig.cell_size``, 0.5 m by default), estimated in four vectorised
stages:

1. **Low quantile per cell.** The ``low_quantile`` height of the points in each coarse cell (a
   low quantile, not the minimum, so in a dense cell single points below the surface do not
   drag the ground down; in a sparse one the lowest return is the quantile: stage 2).
2. **Below-ground outlier rejection.** Multipath returns (a beam reflected off shiny tiles, wet
   asphalt or glass comes back late and is placed along the beam beyond the surface, metres
   below it on a real HDL-64 scan) can be the lowest returns of a cell, and stage 3 takes the
   lowest cells as ground. A cell's low band (its returns within ``ground_tolerance`` of its
   low quantile) is judged against its neighbours within ``support_radius``: when it lies more
   than ``ground_tolerance`` below the lower quartile of their low bands (each neighbour weighted
   by its low band's returns, capped at ``min_support``, so neither a few outlier cells nor a
   dense car roof outvote the rest) and is weak (fewer than ``min_support`` returns, or fewer
   than the cell's own returns at the neighbours' level), it is an outlier: its returns are set
   aside and the cell's next returns are judged, for a few rounds. Cells with too few
   neighbours to judge (between far scan rings) are judged against a local plane through the
   judged cells around them. A dense, coherent outlier (the mirror image of a wall in a wet
   floor) is not caught; a real low spot seen by only a few returns below a well-observed
   surround is taken for one (its returns then stay below the ground: classified as ground, the
   cheaper error).
3. **Slope cone.** Ground cannot rise faster than ``max_slope_deg`` between cells:
   ``g(c) = min_n (z_low(n) + tan(max_slope) * |c - n|)``, computed with iterated grey erosion
   under a 3x3 cone. A cell whose low quantile sits above that bound by more than
   ``ground_tolerance`` saw no ground (a car roof, the upper part of a wall, a canopy) and is
   marked unsupported; its ground comes from its neighbours instead. (The cone is why stage 2
   matters: one cell 3 m too low pulls the bound down for 5 m around it.)
4. **Plane refit.** Points within a band around the stage-3 surface are ground inliers; a
   least-squares plane per cell (ridge-regularised so one scan line across a cell still gives a
   stable estimate) gives the height at the cell centre. Done twice with a tightening band.
   This removes the low bias that a quantile has on a slope.

Cells without ground support take the height of the nearest supported cell within
``fill_radius``; beyond it they are NaN. Heights are in the points' frame (``odom``), metres.

``estimate_ground(points_odom, grid_spec)`` returns a ``Grid2D`` of ground height on any lattice
(bilinear interpolation between coarse cell centres); ``estimate_ground_coarse`` returns the
coarse ``GroundEstimate`` that the LiDAR ESDF mapper keeps and fuses over time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.grid import Grid2D

_BIG = np.float32(1e6)  # stands in for "no value" inside min-filters


@dataclass(frozen=True)
class GroundConfig:
    """Ground estimation parameters.

    Attributes:
        cell_size: [m] coarse ground lattice spacing.
        max_slope_deg: [deg] steepest slope still followed as ground.
        low_quantile: [1] quantile of a cell's heights taken as its stage-1 ground.
        min_points: [1] points a cell needs for a stage-1 value (and for a plane fit).
        ground_tolerance: [m] half-width of the final inlier band around the ground surface;
            also how far above the slope cone a cell's low quantile may sit before the cell is
            treated as having no visible ground.
        fill_radius: [m] how far the nearest supported cell's height is extended into cells
            without ground support; NaN beyond.
        ridge: [1] plane-fit regulariser as a fraction of a well-spread cell's variance
            (cell_size^2 / 12); keeps fits stable for points on one scan line.
        column_size: [m] side of the vertical columns used to reject walls: a point more than
            ``ground_tolerance`` above the lowest point of its column is never a ground inlier
            (the foot of a wall or trunk is, the rest of it is not).
        support_radius: [m] neighbourhood of a cell for the below-ground outlier test (cell
            centres within this distance).
        min_support: [1] returns a cell's low band (its returns within ``ground_tolerance`` of
            its low quantile) needs to stand when it lies more than ``ground_tolerance`` below
            the lower quartile of its neighbours' low bands (those within ``support_radius``);
            a weaker low band, or one with fewer returns than the cell holds at its neighbours'
            level, is a below-ground outlier. 1 disables the rejection.
    """

    cell_size: float = 0.5
    max_slope_deg: float = 30.0
    low_quantile: float = 0.05
    min_points: int = 1
    ground_tolerance: float = 0.12
    fill_radius: float = 4.0
    ridge: float = 0.1
    column_size: float = 0.1
    support_radius: float = 1.0
    min_support: int = 5

    def __post_init__(self) -> None:
        check_range("cell_size", self.cell_size, 0.0, 10.0, lo_open=True)
        check_range("max_slope_deg", self.max_slope_deg, 0.0, 80.0, lo_open=True)
        check_range("low_quantile", self.low_quantile, 0.0, 0.5)
        check_range("min_points", self.min_points, 1, 1000)
        check_range("ground_tolerance", self.ground_tolerance, 0.0, 2.0, lo_open=True)
        check_range("fill_radius", self.fill_radius, 0.0, 1000.0)
        check_range("ridge", self.ridge, 0.0, 100.0)
        check_range("column_size", self.column_size, 0.0, 10.0, lo_open=True)
        check_range("support_radius", self.support_radius, 0.0, 20.0)
        check_range("min_support", self.min_support, 1, 100000)

    @property
    def max_slope(self) -> float:
        """tan(max_slope_deg): the largest height change per metre."""
        return math.tan(math.radians(self.max_slope_deg))


@dataclass
class GroundEstimate:
    """A coarse ground height field.

    Attributes:
        height: [rows, cols] float32 ground height [m] at cell centres, NaN where unknown
            (no support within ``fill_radius``).
        supported: [rows, cols] bool, cells whose height came from their own ground points
            (or from the prior), not from filling.
        n_ground: [rows, cols] int32 number of ground inlier points per cell this scan.
        origin: (x, y) of cell (0, 0)'s centre [m].
        cell_size: lattice spacing [m].
        n_outliers: [rows, cols] int32 returns per cell set aside as below-ground outliers
            this scan (None when not computed).
    """

    height: np.ndarray
    supported: np.ndarray
    n_ground: np.ndarray
    origin: tuple[float, float]
    cell_size: float
    n_outliers: np.ndarray | None = None

    def grid(self) -> Grid2D:
        """The coarse height field as a ``Grid2D``."""
        return Grid2D(self.height, self.origin, self.cell_size)

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """Ground height [N] float32 at points ``xy`` [N, 2] (bilinear, NaN-aware; NaN where unknown)."""
        return bilinear(self.height, self.origin, self.cell_size, xy)


def bilinear(values: np.ndarray, origin: tuple[float, float], spacing: float, xy: np.ndarray) -> np.ndarray:
    """NaN-aware bilinear interpolation of a lattice at points.

    Args:
        values: [rows, cols] float lattice values at cell centres (row ~ +y, col ~ +x), NaN unknown.
        origin: (x, y) of cell (0, 0)'s centre [m]; spacing: lattice spacing [m].
        xy: [N, 2] query points [m].

    Returns:
        [N] float32: the weighted mean of the valid corners (weights renormalised), NaN when no
        corner is valid. Up to half a cell beyond the outer cell centres the field is
        extrapolated linearly; farther out it clamps to the border cells.
    """
    return _BilinearQuery(values.shape, origin, spacing, xy).sample(values)


class _BilinearQuery:
    """``bilinear``'s corners and linear weights of fixed query points, for sampling several
    lattices of one shape and placement at them (the geometry is computed once).

    Args:
        shape: (rows, cols) of the lattices; origin, spacing, xy: as ``bilinear``'s.
    """

    def __init__(self, shape: tuple[int, int], origin: tuple[float, float], spacing: float, xy: np.ndarray) -> None:
        rows, cols = shape
        xy = np.asarray(xy, dtype=np.float64)
        # within half a cell outside the outer centres the field is extrapolated linearly (when all
        # four corners are known); farther out it clamps to the border cells
        fx = np.clip((xy[:, 0] - origin[0]) / spacing, -0.5, cols - 0.5)
        fy = np.clip((xy[:, 1] - origin[1]) / spacing, -0.5, rows - 0.5)
        c0 = np.clip(np.floor(fx).astype(np.int64), 0, max(cols - 2, 0))
        r0 = np.clip(np.floor(fy).astype(np.int64), 0, max(rows - 2, 0))
        c1 = np.minimum(c0 + 1, cols - 1)
        r1 = np.minimum(r0 + 1, rows - 1)
        self.n = len(xy)
        self.ax_lin = (fx - c0).astype(np.float32) if cols > 1 else np.zeros(self.n, np.float32)
        self.ay_lin = (fy - r0).astype(np.float32) if rows > 1 else np.zeros(self.n, np.float32)
        # flat indices of the four corners (r0, c0), (r0, c1), (r1, c0), (r1, c1)
        self.corners = (r0 * cols + c0, r0 * cols + c1, r1 * cols + c0, r1 * cols + c1)

    def sample(self, values: np.ndarray) -> np.ndarray:
        """[N] float32 interpolated ``values`` [rows, cols] at the query points."""
        flat = values.reshape(-1)
        corners = [np.take(flat, i) for i in self.corners]
        valid = [np.isfinite(v) for v in corners]
        all_ok = valid[0] & valid[1] & valid[2] & valid[3]
        all_ok_everywhere = bool(all_ok.all())
        if all_ok_everywhere:  # the common case: no weight to renormalise, no NaN to mask
            ax, ay = self.ax_lin, self.ay_lin
        else:
            ax = np.where(all_ok, self.ax_lin, np.clip(self.ax_lin, 0.0, 1.0))
            ay = np.where(all_ok, self.ay_lin, np.clip(self.ay_lin, 0.0, 1.0))
        bx, by = 1 - ax, 1 - ay
        weights = [bx * by, ax * by, bx * ay, ax * ay]
        acc = np.zeros(self.n, dtype=np.float32)
        wsum = np.zeros(self.n, dtype=np.float32)
        for v, ok, w in zip(corners, valid, weights):  # the four corners
            if not all_ok_everywhere:
                w = np.where(ok, w, 0.0).astype(np.float32)
                v = np.where(ok, v, 0.0)
            acc += w * v
            wsum += w
        with np.errstate(invalid="ignore", divide="ignore"):
            out = acc / wsum
        out[~(wsum > 1e-6)] = np.nan
        return out.astype(np.float32, copy=False)


def _cell_index(xy: np.ndarray, origin: tuple[float, float], cell: float, shape: tuple[int, int]):
    """Flat coarse-cell index [N] int64 of points and whether they fall inside."""
    col = np.floor((xy[:, 0] - origin[0]) / cell + 0.5).astype(np.int64)
    row = np.floor((xy[:, 1] - origin[1]) / cell + 0.5).astype(np.int64)
    inside = (row >= 0) & (row < shape[0]) & (col >= 0) & (col < shape[1])
    return row * shape[1] + col, inside


def _f32_sort_key(v: np.ndarray) -> np.ndarray:
    """[N] int64 in [0, 2^32): an order-preserving integer for each float32 of ``v`` (not NaN;
    -0.0 counts as +0.0). ``(group << 32) | _f32_sort_key(v)`` sorts (group, v) pairs as a
    lexicographic sort would, in one integer sort."""
    b = (np.asarray(v, dtype=np.float32) + np.float32(0.0)).view(np.int32).astype(np.int64)
    return np.where(b < 0, b ^ 0x7FFFFFFF, b) + (1 << 31)


def _f32_from_sort_key(key: np.ndarray) -> np.ndarray:
    """[N] float32 back from the low 32 bits of keys made with ``_f32_sort_key``."""
    b = (np.asarray(key, dtype=np.int64) & 0xFFFFFFFF) - (1 << 31)
    return np.where(b < 0, b ^ 0x7FFFFFFF, b).astype(np.int32).view(np.float32)


def _window_offsets(radius_cells: float) -> list[tuple[int, int, float]]:
    """(d_row, d_col, distance in cells) of the lattice offsets within ``radius_cells``, (0, 0) excluded."""
    r = int(math.floor(radius_cells + 1e-9))
    return [
        (dr, dc, math.hypot(dr, dc))
        for dr in range(-r, r + 1)
        for dc in range(-r, r + 1)
        if 0 < math.hypot(dr, dc) <= radius_cells + 1e-9
    ]


_NEIGHBOUR_QUANTILE = 0.25  # a low band is judged against the lower quartile of its neighbours' low bands
_MIN_NEIGHBOURS = 3  # neighbours with a value needed to judge a cell at all
_MAX_STRIP_ROUNDS = 4  # low bands set aside per cell at most (stacked outliers: -5 m, then -4 m, then ground)


def _neighbour_low(
    z_low: np.ndarray, weight: np.ndarray, radius_cells: float, tol: float
) -> tuple[np.ndarray, np.ndarray]:
    """Which cells lie more than ``tol`` below the weighted lower quartile ``Q`` of their
    neighbours' low bands within ``radius_cells``, and that quartile there.

    Each neighbour (the cell itself excluded) counts with its weight (its low band's returns,
    capped at ``min_support`` by the caller), so a few outlier cells with one or two returns each
    do not outvote the ground around them, and a dense car roof does not outvote it either. The
    lower quartile, not the median, so a ground cell beside a car or a wall (up to three quarters
    of its neighbourhood higher) is not judged by the car; on planar ground of any slope it lies
    below the cell's own value (the neighbours are symmetric about it). ``z < Q - tol`` holds
    exactly when the neighbours at or below ``z + tol`` weigh less than a quarter of all, so the
    test needs no sort; ``Q`` itself is sorted out for the cells below it only.

    Args:
        z_low: [rows, cols] float64 low quantile per cell [m], NaN where none.
        weight: [rows, cols] float64 weight per cell (0 where none).

    Returns:
        (judged [rows, cols] bool: at least ``_MIN_NEIGHBOURS`` neighbours have a value;
        q [rows, cols] float64: ``Q`` where the cell is judged and below it, NaN elsewhere).
    """
    rows, cols = z_low.shape
    offs = _window_offsets(radius_cells)
    q = np.full(z_low.shape, np.nan)
    if not offs:
        return np.zeros(z_low.shape, dtype=bool), q
    r = max(max(abs(dr), abs(dc)) for dr, dc, _ in offs)
    valid = np.isfinite(z_low) & (weight > 0)
    zp = np.full((rows + 2 * r, cols + 2 * r), np.inf)
    zp[r : r + rows, r : r + cols] = np.where(valid, z_low, np.inf)
    wp = np.zeros((rows + 2 * r, cols + 2 * r))
    wp[r : r + rows, r : r + cols] = np.where(valid, weight, 0.0)
    vp = wp > 0
    z_top = z_low + tol
    w_low = np.zeros(z_low.shape)
    w_all = np.zeros(z_low.shape)
    k = np.zeros(z_low.shape, dtype=np.int32)
    with np.errstate(invalid="ignore"):
        for dr, dc, _ in offs:  # a loop over the window's offsets, not over cells
            win = (slice(r + dr, r + dr + rows), slice(r + dc, r + dc + cols))
            wn = wp[win]
            w_all += wn
            np.add(w_low, wn, out=w_low, where=zp[win] <= z_top)  # w_low never holds -0.0: skipping == adding 0.0
            k += vp[win]
        judged = np.isfinite(z_low) & (k >= _MIN_NEIGHBOURS)
        below = judged & (w_low < _NEIGHBOUR_QUANTILE * w_all)
    ri, ci = np.nonzero(below)
    if len(ri):
        z_n = np.stack([zp[ri + r + dr, ci + r + dc] for dr, dc, _ in offs], axis=-1)  # [M, K]
        w_n = np.stack([wp[ri + r + dr, ci + r + dc] for dr, dc, _ in offs], axis=-1)
        order = np.argsort(z_n, axis=-1)  # empty neighbours (inf, weight 0) last
        cum = np.cumsum(np.take_along_axis(w_n, order, axis=-1), axis=-1)
        idx = np.argmax(cum >= _NEIGHBOUR_QUANTILE * cum[:, -1:], axis=-1)
        q[ri, ci] = np.take_along_axis(np.take_along_axis(z_n, order, axis=-1), idx[:, None], axis=-1)[:, 0]
    return judged, q


def _supported_low(
    flat: np.ndarray, z: np.ndarray, shape: tuple[int, int], cfg: GroundConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell low quantile of z with below-ground outliers set aside (stages 1 and 2).

    Points are sorted by (cell, height) once. A cell's low band (its returns within
    ``ground_tolerance`` of its low quantile) is an outlier when it lies more than
    ``ground_tolerance`` below the weighted lower quartile of its neighbours' low bands within
    ``support_radius`` (``_neighbour_low``) and is weak: fewer than ``min_support`` returns, or
    fewer than the cell's own returns at that quartile's level (from ``ground_tolerance`` below
    to ``ground_tolerance + tan(max_slope) * cell_size`` above it). A weak cell with too few
    neighbours to judge is an outlier when it lies more than ``ground_tolerance`` below the
    local plane (``fill_ground``, out to ``fill_radius``) through the judged cells that passed.
    An outlier cell drops the band and takes the quantile of its remaining returns, for up to
    ``_MAX_STRIP_ROUNDS`` rounds, all cells at once; a cell still an outlier after them has no
    value. Rejecting a few real low returns costs little (they stay below the ground, classified
    as ground); keeping an outlier costs much (through the slope cone it lowers the ground for
    metres around it, and the ground there then reads as obstacle, people as overhang).

    Args:
        flat: [N] int64 flat cell index; z: [N] float32 heights [m]; shape: (rows, cols).

    Returns:
        (z_low [rows, cols] float32, NaN for cells with fewer than ``min_points`` returns or
        without a ground value; n_outliers [rows, cols] int32 returns set aside per cell).
    """
    ncell = shape[0] * shape[1]
    n_out = np.zeros(ncell, dtype=np.int32)
    if len(flat) == 0:
        return np.full(shape, np.nan, dtype=np.float32), n_out.reshape(shape)
    if z.dtype == np.float32:  # one int64 sort of (cell, height) keys, the same order as lexsort
        key = np.sort((flat.astype(np.int64) << 32) | _f32_sort_key(z))
        fs, zs = key >> 32, _f32_from_sort_key(key).astype(np.float64)
    else:
        order = np.lexsort((z, flat))
        fs, zs = flat[order], z[order].astype(np.float64)
    first = np.flatnonzero(np.r_[True, fs[1:] != fs[:-1]])
    cells = fs[first]
    count = np.diff(np.r_[first, len(fs)])
    # one sorted key over (cell, height): the low band's end is one searchsorted per cell
    z0 = float(zs.min())
    step = cfg.max_slope * cfg.cell_size  # height change across one cell on the steepest ground
    span = float(zs.max()) - z0 + cfg.ground_tolerance + step + 1.0  # no query reaches the next cell's keys
    key = fs.astype(np.float64) * span + (zs - z0)
    off = np.zeros(len(cells), dtype=np.int64)  # returns set aside at the bottom of each cell
    far = None
    for rnd in range(_MAX_STRIP_ROUNDS + 1):  # a few rounds over all cells at once
        left = count - off
        ok = left >= cfg.min_points
        pick = first + off + np.floor(cfg.low_quantile * np.maximum(left - 1, 0)).astype(np.int64)
        zl = np.where(ok, zs[np.minimum(pick, len(zs) - 1)], np.nan)
        z_low = np.full(ncell, np.nan)
        z_low[cells] = zl
        if cfg.min_support <= 1:
            break
        hi = np.searchsorted(key, cells * span + (np.nan_to_num(zl) - z0) + cfg.ground_tolerance, side="right")
        band = np.where(ok, hi - (first + off), 0)
        band_grid = np.zeros(ncell)
        band_grid[cells] = np.minimum(band, cfg.min_support)  # votes: a weak cell counts less, a dense one no more
        judged, ref = _neighbour_low(
            z_low.reshape(shape), band_grid.reshape(shape), cfg.support_radius / cfg.cell_size, cfg.ground_tolerance
        )
        judged, ref = judged.reshape(-1)[cells], ref.reshape(-1)[cells]
        below = np.isfinite(ref)  # more than ground_tolerance below the neighbours' lower quartile
        # the cell's own returns at its neighbours' ground level speak against its low band
        r_c = np.nan_to_num(ref) - z0
        at_ref = np.searchsorted(key, cells * span + r_c + cfg.ground_tolerance + step, side="right")
        at_ref -= np.searchsorted(key, cells * span + r_c - cfg.ground_tolerance, side="left")
        weak = ok & ((band < cfg.min_support) | (below & (band < at_ref)))
        bad = weak & below
        if far is None:
            # cells with too few neighbours to judge (between far scan rings) are judged against a
            # local plane through the judged cells around them that passed (this first round's),
            # out to fill_radius: solved only at the cells that need it, when they first do
            passed = np.zeros(ncell, dtype=bool)
            passed[cells] = ok & judged & ~bad
            far_in = (z_low.reshape(shape).copy(), passed.reshape(shape), cfg.fill_radius / cfg.cell_size)
            far_near = _fill_nearest(*far_in)
            far = np.full(ncell, np.nan, dtype=np.float32)  # float32, as fill_ground's
            far_done = np.zeros(ncell, dtype=bool)
        need = cells[weak & ~judged]
        need = need[~far_done[need]]
        if len(need):
            far[need] = _plane_fill(*far_in, far_near, need)
            far_done[need] = True
        with np.errstate(invalid="ignore"):
            bad |= weak & ~judged & (zl < far[cells] - cfg.ground_tolerance)
        if not bad.any():
            break
        if rnd == _MAX_STRIP_ROUNDS:
            z_low[cells[bad]] = np.nan  # still an outlier: no ground value in this cell
            break
        off = off + np.where(bad, band, 0)
    n_out[cells] = off
    return z_low.astype(np.float32).reshape(shape), n_out.reshape(shape)


def slope_cone(z: np.ndarray, step: float, max_iter: int | None = None) -> np.ndarray:
    """Lower envelope of cones: ``min_n (z[n] + step * d(c, n) / spacing)`` over the 8-connected chamfer metric.

    Iterated 3x3 grey erosion (each pass ``g(c) = min(g(c), g(n) + step * d(c, n))`` over the 8
    neighbours, in float32), written as shifted views of a padded lattice: per pass, the minima
    over the 4 axial and the 4 diagonal neighbours, each plus its one step (float addition is
    monotone, so ``min(a, b) + s == min(a + s, b + s)`` exactly). Bit-identical to
    ``ndimage.grey_erosion`` under the same structure in ``nearest`` mode (a replicated border
    value plus a step never undercuts the real neighbour it copies), at a fraction of its cost
    on these small lattices.

    Args:
        z: [rows, cols] float32 heights, NaN where none.
        step: [m] allowed rise per lattice spacing (tan(max_slope) * spacing).
        max_iter: erosion passes (default: until stable, at most rows + cols).

    Returns:
        [rows, cols] float32 bound, NaN where no cell had a value.
    """
    rows, cols = z.shape
    g = np.where(np.isfinite(z), z, _BIG).astype(np.float32)
    # the steps as the erosion structure holds them (float32), negated: input - structure
    d = np.array([1.0, math.sqrt(2)], dtype=np.float32)
    s_axis, s_diag = -(-step * d)
    # padded with +inf: a border neighbour that does not exist never wins
    p = np.full((rows + 2, cols + 2), np.inf, dtype=np.float32)
    vert = np.empty((rows, cols + 2), dtype=np.float32)
    axial = np.empty((rows, cols), dtype=np.float32)
    diag = np.empty((rows, cols), dtype=np.float32)
    nxt = np.empty((rows, cols), dtype=np.float32)
    inner = p[1:-1, 1:-1]
    n = max_iter if max_iter is not None else rows + cols
    for _ in range(n):  # passes over the whole lattice, not a loop over cells
        inner[...] = g
        np.minimum(p[:-2, :], p[2:, :], out=vert)  # rows above and below, every column
        np.minimum(vert[:, :-2], vert[:, 2:], out=diag)
        np.minimum(p[1:-1, :-2], p[1:-1, 2:], out=axial)
        np.minimum(axial, vert[:, 1:-1], out=axial)
        np.add(axial, s_axis, out=axial)
        np.add(diag, s_diag, out=diag)
        np.minimum(g, axial, out=nxt)
        np.minimum(nxt, diag, out=nxt)
        if np.array_equal(nxt, g):
            break
        g, nxt = nxt, g
    g[g >= _BIG * 0.5] = np.nan
    return g


def _column_min(pts: np.ndarray, size: float) -> np.ndarray:
    """Lowest z [N] of each point's vertical column (square columns of side ``size``)."""
    if len(pts) == 0:
        return np.zeros(0, dtype=np.float32)
    ix = np.floor(pts[:, 0] / size).astype(np.int64)
    iy = np.floor(pts[:, 1] / size).astype(np.int64)
    x0, y0 = ix.min(), iy.min()
    nx, ny = ix.max() - x0 + 1, iy.max() - y0 + 1
    if nx * ny <= max(8 * len(pts), 1 << 18):  # a dense lattice of columns over the points' extent
        inv, n = (ix - x0) * ny + (iy - y0), int(nx * ny)
    else:  # spread thin: number the occupied columns instead
        _, inv = np.unique((ix << 32) ^ (iy & 0xFFFFFFFF), return_inverse=True)
        n = int(inv.max()) + 1
    # in float64: numpy's minimum.at is many times faster on it than on float32, and widening
    # float32 is exact and monotone (the minimum commutes with it)
    zmin = np.full(n, np.inf)
    np.minimum.at(zmin, inv, pts[:, 2].astype(np.float64))
    return zmin.astype(np.float32)[inv]


def _box_sum(a: np.ndarray, size: int) -> np.ndarray:
    """Sum over the ``size`` x ``size`` window around each cell of a [rows, cols] float64 lattice
    (zeros beyond it): ``ndimage.uniform_filter(a, size, mode="constant") * size**2``, as its two
    1D passes called directly (the same passes, without the n-D wrapper's per-call overhead)."""
    m = ndimage.uniform_filter1d(a, size, axis=0, mode="constant", cval=0.0)
    ndimage.uniform_filter1d(m, size, axis=1, output=m, mode="constant", cval=0.0)
    return m * (size * size)


def _plane_fit(
    flat: np.ndarray, xy: np.ndarray, z: np.ndarray, shape: tuple[int, int], origin: tuple[float, float], cfg: GroundConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Ground height at each cell centre from a plane through the inlier points of its 3x3 cells.

    Moving least squares: per-cell point moments (bincount) are summed over the 3x3
    neighbourhood (box filter) and one ridge-regularised 3x3 system per cell is solved, so a cell
    with a single point, or with points on one scan line, still gets its slope from its
    neighbours. Exact on planar ground.

    Args:
        flat: [M] int64 flat cell index of each inlier point; xy: [M, 2] [m]; z: [M] [m].

    Returns:
        (height [rows, cols] float32, NaN where the cell has fewer than ``min_points`` own
        inliers; own inlier count [rows, cols] int32).
    """
    rows, cols = shape
    ncell = rows * cols
    c = cfg.cell_size
    count = np.bincount(flat, minlength=ncell).reshape(shape)
    out = np.full(shape, np.nan, dtype=np.float32)
    if len(flat) == 0:
        return out, count.astype(np.int32)
    # coordinates relative to the lattice origin, in metres
    x = xy[:, 0].astype(np.float64) - origin[0]
    y = xy[:, 1].astype(np.float64) - origin[1]
    zz = z.astype(np.float64)

    def mom(w=None):
        m = np.bincount(flat, weights=w, minlength=ncell).reshape(shape).astype(np.float64)
        return _box_sum(m, 3)

    n, sx, sy, sz = mom(), mom(x), mom(y), mom(zz)
    sxx, syy, sxy, sxz, syz = mom(x * x), mom(y * y), mom(x * y), mom(x * zz), mom(y * zz)
    zmin = np.full(ncell, np.inf)
    zmax = np.full(ncell, -np.inf)
    np.minimum.at(zmin, flat, zz)
    np.maximum.at(zmax, flat, zz)
    zmin = ndimage.minimum_filter(zmin.reshape(shape), size=3, mode="nearest")
    zmax = ndimage.maximum_filter(zmax.reshape(shape), size=3, mode="nearest")

    own = count >= max(cfg.min_points, 1)
    if not own.any():
        return out, count.astype(np.int32)
    r_i, c_i = np.nonzero(own)
    cx, cy = c_i * c, r_i * c  # cell centres relative to the origin
    N, Sx, Sy, Sz = n[own], sx[own], sy[own], sz[own]
    # moments about the cell centre
    mx, my = Sx - cx * N, Sy - cy * N
    mxx = sxx[own] - 2 * cx * Sx + cx * cx * N
    myy = syy[own] - 2 * cy * Sy + cy * cy * N
    mxy = sxy[own] - cx * Sy - cy * Sx + cx * cy * N
    mxz, myz = sxz[own] - cx * Sz, syz[own] - cy * Sz
    lam = cfg.ridge * N * c * c / 12.0 + 1e-9
    A = np.stack([np.stack([N, mx, my], -1), np.stack([mx, mxx + lam, mxy], -1), np.stack([my, mxy, myy + lam], -1)], -2)
    b = np.stack([Sz, mxz, myz], -1)
    sol = np.linalg.solve(A, b[..., None])[..., 0]
    h, gx, gy = sol[:, 0], sol[:, 1], sol[:, 2]
    steep = np.hypot(gx, gy) > cfg.max_slope
    h = np.where(steep, Sz / N, h)  # a fit steeper than ground can be is not ground: the mean height instead
    slack = cfg.max_slope * c
    h = np.clip(h, zmin[own] - slack, zmax[own] + slack)
    out[own] = h.astype(np.float32)
    return out, count.astype(np.int32)


def estimate_ground_coarse(
    points: np.ndarray,
    origin: tuple[float, float],
    shape: tuple[int, int],
    cfg: GroundConfig = GroundConfig(),
    prior: np.ndarray | None = None,
) -> GroundEstimate:
    """Ground height field on a coarse lattice from one scan.

    Args:
        points: [N, 3] float32 points in a z-up frame (``odom``) [m], NaN-free.
        origin: (x, y) of coarse cell (0, 0)'s centre [m]; shape: (rows, cols) of the lattice.
        cfg: ground parameters (``cfg.cell_size`` is the lattice spacing).
        prior: optional [rows, cols] float32 ground heights from earlier scans (NaN unknown):
            used where this scan has no ground support, and as a bound for the slope cone.

    Returns:
        ``GroundEstimate`` on the lattice.
    """
    c = cfg.cell_size
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    flat, inside = _cell_index(pts[:, :2], origin, c, shape)
    flat, pts = flat[inside], pts[inside]
    z = pts[:, 2]
    step = cfg.max_slope * c

    # Stages 1-2: low quantile per cell, below-ground outliers set aside.
    z_low, n_outliers = _supported_low(flat, z, shape, cfg)
    # Stage 3: slope cone (prior cells take part as bounds).
    cone_in = z_low if prior is None else np.where(np.isfinite(z_low), z_low, prior)
    if prior is not None:
        cone_in = np.fmin(cone_in, np.where(np.isfinite(prior), prior + cfg.ground_tolerance, np.nan))
    bound = slope_cone(cone_in, step)
    seen = np.isfinite(z_low) & (z_low <= bound + cfg.ground_tolerance)
    g0 = np.where(seen, np.fmin(z_low, bound), np.nan).astype(np.float32)

    # Stage 4: inlier band around the surface, plane refit, twice with a tightening band.
    vertical_ok = (z - _column_min(pts, cfg.column_size)) <= cfg.ground_tolerance
    est = g0
    n_ground = np.zeros(shape, dtype=np.int32)
    query = _BilinearQuery(shape, origin, c, pts[:, :2])  # the same points in both rounds
    for above in (cfg.ground_tolerance + step * 0.5, cfg.ground_tolerance):
        g_pts = query.sample(est)
        dz = z - g_pts
        inl = vertical_ok & np.isfinite(dz) & (dz >= -cfg.ground_tolerance - step * 0.5) & (dz <= above)
        h, n_ground = _plane_fit(flat[inl], pts[inl, :2], z[inl], shape, origin, cfg)
        # keep only cells whose own stage-3 value was a ground observation
        est = np.where(np.isfinite(g0), np.where(np.isfinite(h), h, g0), np.nan).astype(np.float32)

    supported = np.isfinite(est)
    if prior is not None:
        use_prior = ~supported & np.isfinite(prior)
        est = np.where(use_prior, prior, est).astype(np.float32)
        supported = supported | use_prior
    height = fill_ground(est, supported, cfg.fill_radius / c)
    return GroundEstimate(
        height.astype(np.float32), supported, n_ground, (float(origin[0]), float(origin[1])), c, n_outliers
    )


def _fill_nearest(values: np.ndarray, valid: np.ndarray, radius_cells: float) -> np.ndarray:
    """Values with invalid cells taken from the nearest valid cell within ``radius_cells``; NaN beyond."""
    if valid.all():
        return values.astype(np.float32, copy=True)
    if not valid.any():
        return np.full(values.shape, np.nan, dtype=np.float32)
    dist, (ri, ci) = ndimage.distance_transform_edt(~valid, return_indices=True)
    out = values[ri, ci].astype(np.float32)
    out[dist > radius_cells] = np.nan
    return out


def fill_ground(values: np.ndarray, valid: np.ndarray, radius_cells: float, min_cells: int = 1) -> np.ndarray:
    """Fill cells without ground support by a local plane through the supported cells around them.

    For each unsupported cell, a least-squares plane through the supported cell heights in the
    (2r+1) x (2r+1) window around it (r = ``radius_cells``), ridge-regularised, is evaluated at
    the cell (moving least squares, with box-filter moments, so it is exact on planar ground and
    costs the same for any window). Cells with fewer than ``min_cells`` supported cells in their
    window take the nearest supported cell's height; cells farther than ``radius_cells`` from any
    supported cell are NaN.

    Args:
        values: [rows, cols] float32 heights [m] (only ``valid`` cells are read).
        valid: [rows, cols] bool supported cells.
        radius_cells: fill radius in cells.

    Returns:
        [rows, cols] float32 heights, NaN where nothing is within reach.
    """
    near = _fill_nearest(values, valid, radius_cells)
    if valid.all() or not valid.any():
        return near
    return _plane_fill(values, valid, radius_cells, near, np.arange(near.size), min_cells).reshape(near.shape)


def _plane_fill(
    values: np.ndarray, valid: np.ndarray, radius_cells: float, near: np.ndarray, cells: np.ndarray, min_cells: int = 1
) -> np.ndarray:
    """``fill_ground(values, valid, radius_cells, min_cells)`` at the flat indices ``cells`` [M]
    only: [M] float32. ``near`` is ``_fill_nearest(values, valid, radius_cells)``. The moments are
    box sums over the whole lattice; the planes are solved at the requested cells alone (each
    cell's system is its own, so the values are those of the full fill)."""
    out = near.reshape(-1)[cells]
    if valid.all() or not valid.any():
        return out
    r = max(1, int(math.ceil(radius_cells)))
    size = 2 * r + 1
    rows, cols = values.shape
    xx = np.arange(cols, dtype=np.float64)[None, :]  # broadcast: the same products as full lattices
    yy = np.arange(rows, dtype=np.float64)[:, None]
    w = valid.astype(np.float64)
    h = np.where(valid, values, 0.0).astype(np.float64)

    def box(a):
        return _box_sum(a, size).reshape(-1)[idx]

    wx, wy = w * xx, w * yy
    sw = _box_sum(w, size).reshape(-1)
    todo = ~valid.reshape(-1)[cells] & np.isfinite(out) & (sw[cells] >= min_cells)
    if not todo.any():
        return out
    idx = cells[todo]
    ri, ci = np.divmod(idx, cols)
    X, Y = ci.astype(np.float64), ri.astype(np.float64)
    sx, sy = box(wx), box(wy)
    sxx, syy, sxy = box(wx * xx), box(wy * yy), box(wx * yy)
    sh, sxh, syh = box(w * h), box(wx * h), box(wy * h)
    sw = sw[idx]
    # moments about each cell's own position (dx = x_n - x_c)
    mx = sx - X * sw
    my = sy - Y * sw
    mxx = sxx - 2 * X * sx + X * X * sw
    myy = syy - 2 * Y * sy + Y * Y * sw
    mxy = sxy - X * sy - Y * sx + X * Y * sw
    mxh = sxh - X * sh
    myh = syh - Y * sh
    lam = 0.05 * np.maximum(sw, 1.0)  # ridge on the slope terms [cells^2 per supported cell]
    A_t = np.stack(
        [np.stack([sw, mx, my], -1), np.stack([mx, mxx + lam, mxy], -1), np.stack([my, mxy, myy + lam], -1)], -2
    )
    b_t = np.stack([sh, mxh, myh], -1)
    det_ok = np.abs(np.linalg.det(A_t)) > 1e-9
    sol = np.zeros_like(b_t)
    sol[det_ok] = np.linalg.solve(A_t[det_ok], b_t[det_ok][..., None])[..., 0]
    out[todo] = np.where(det_ok, sol[:, 0], out[todo]).astype(np.float32)
    return out


def coarse_lattice_for(grid_spec: Grid2D, cell_size: float) -> tuple[tuple[float, float], tuple[int, int]]:
    """A coarse lattice (origin, shape) of spacing ``cell_size`` whose cells tile ``grid_spec``'s extent."""
    x0 = grid_spec.origin[0] - 0.5 * grid_spec.resolution
    y0 = grid_spec.origin[1] - 0.5 * grid_spec.resolution
    cols = max(1, int(math.ceil(grid_spec.cols * grid_spec.resolution / cell_size - 1e-9)))
    rows = max(1, int(math.ceil(grid_spec.rows * grid_spec.resolution / cell_size - 1e-9)))
    return (x0 + 0.5 * cell_size, y0 + 0.5 * cell_size), (rows, cols)


def upsample(est: GroundEstimate, grid_spec: Grid2D) -> Grid2D:
    """The coarse field sampled at ``grid_spec``'s cell centres (bilinear), NaN where the
    containing coarse cell is unknown."""
    xs, ys = grid_spec.xs(), grid_spec.ys()
    # Separable: interpolate along x for every coarse row, then along y (exact bilinear).
    rows, cols = est.height.shape
    c = est.cell_size
    fx = np.clip((xs - est.origin[0]) / c, 0.0, cols - 1.0)
    fy = np.clip((ys - est.origin[1]) / c, 0.0, rows - 1.0)
    X, Y = np.meshgrid(xs, ys)
    h = bilinear(est.height, est.origin, c, np.stack([X.ravel(), Y.ravel()], axis=1)).reshape(grid_spec.shape)
    # cells whose own coarse cell is unknown stay NaN (no bleeding across the boundary)
    own_c = np.clip(np.floor(fx + 0.5).astype(np.int64), 0, cols - 1)
    own_r = np.clip(np.floor(fy + 0.5).astype(np.int64), 0, rows - 1)
    known = np.isfinite(est.height)[own_r[:, None], own_c[None, :]]
    h = np.where(known, h, np.nan).astype(np.float32)
    return Grid2D(h, grid_spec.origin, grid_spec.resolution, grid_spec.z)


def estimate_ground(
    points_odom: np.ndarray, grid_spec: Grid2D, cfg: GroundConfig = GroundConfig(), prior: Grid2D | None = None
) -> Grid2D:
    """Ground height per cell of ``grid_spec`` from one scan.

    Args:
        points_odom: [N, 3] float32 points in ``odom`` (z up) [m]; NaN rows are ignored.
        grid_spec: the output lattice (its ``data`` is not read; its shape, origin and resolution are).
        cfg: ground parameters.
        prior: optional earlier ground estimate on any lattice (sampled onto the coarse one).

    Returns:
        ``Grid2D`` float32 [rows, cols] of ground height [m] on ``grid_spec``'s lattice, NaN where
        no ground support lies within ``cfg.fill_radius``.
    """
    pts = np.asarray(points_odom, dtype=np.float32).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    origin, shape = coarse_lattice_for(grid_spec, cfg.cell_size)
    prior_c = None
    if prior is not None:
        yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
        centres = np.stack([origin[0] + xx.ravel() * cfg.cell_size, origin[1] + yy.ravel() * cfg.cell_size], axis=1)
        prior_c = prior.sample(centres).astype(np.float32).reshape(shape)
    est = estimate_ground_coarse(pts, origin, shape, cfg, prior_c)
    return upsample(est, grid_spec)
