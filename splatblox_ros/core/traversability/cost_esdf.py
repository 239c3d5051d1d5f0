"""Cost volume to a front-region traversability ESDF.

Input: points sampled from the Gaussian map (``GaussianMapper.sample_points``), each with its
Gaussian's traversability cost ``c in [0, 1]`` and opacity ``o in [0, 1]``, in ``odom``.

1. Grid: an axis-aligned odom grid (5 cm) over the robot's front region F (:class:`FrontRegion`,
   rotating with the heading), on the global cell lattice; cells whose centres lie outside F are
   NaN in the output.
2. Height band: a point counts if its height above the local ground lies in
   ``[height_min, height_max]`` (the ground itself included, canopy above the robot excluded), and
   its opacity reaches ``min_opacity``. A lethal point near the ground (``lethal_min_height``, on by
   default) is dropped unless a raised lethal point lies beside it (a lethal-coloured patch of ground
   is not an obstacle; an obstacle's base is).
3. Cell cost: the opacity-weighted maximum ``max_i(w_i c_i)`` over the cell's points, with weight
   ``w_i = min(1, o_i / full_opacity)``: a point at least ``full_opacity`` opaque counts at its full
   cost, a fainter one in proportion, so a faint floater cannot make a cell lethal while a solid
   obstacle always does (``full_opacity = 1`` gives the plain ``max_i(o_i c_i)``). Cells with no
   points are unknown (NaN), never free; optionally, unknown cells within ``fill_holes`` of
   observed ones take their neighbours' highest cost (conservative), and then the cells of F still
   unknown within ``fill_unknown`` whose nearest observed cell is pliable vegetation take its cost,
   unless the scan shows a return there taller than that vegetation (``fill_height_margin``).
   This fill is what gives the interior of vegetation a cost: the camera sees only the face of a
   shrub or hedge (the occlusion pre-filter drops the scan points behind it), so without it the
   interior is unknown and the fusion falls back to the LiDAR ESDF, which is lethal in foliage (the
   robot stops in front of every hedge opening). A rigid object's face never donates, and the unseen
   cells behind it are nearer to it than to vegetation, so they stay unknown (the LiDAR decides);
   a patch of ground cost inside the vegetation narrower than ``fill_speck_size`` (noise, a gap)
   does not shadow the cells behind it;
   a trunk or post taller than the grass hiding it is not filled either, nor a lethal cell that the
   scan does not confirm now (a hedge the robot inside the shrubs beside it cannot see with the
   LiDAR; it counts as observed, so the unseen hedge behind it stays unknown too). A rigid object no taller
   than the vegetation round it and hidden inside it is seen by neither sensor and takes the
   vegetation's cost.
4. Distance: ``d_gs = min((1 - c) * d_max, d_geo)`` where ``d_geo`` is the signed Euclidean
   distance to the cells whose cost reaches ``lethal_threshold``: for a non-lethal cell, the exact
   centre-to-centre distance to the nearest lethal cell (it equals
   ``scipy.ndimage.distance_transform_edt`` on the same mask, times the resolution); for a lethal
   cell, ``-(distance to the nearest non-lethal cell - resolution)``, so a boundary obstacle cell is
   0 and cells deeper inside are negative. Without any lethal cell ``d_geo = +inf``. The paper's
   ``(1 - c) * d_max`` alone (``d_max`` 100 m there) would give a traversable cell a huge distance
   right next to a tree; the ``min`` keeps its true clearance, and intermediate costs shrink it.

Defaults: ``d_max = 3.2 m`` (the segmentation's "high-resistance vegetation" class, cost 0.75, gets
0.8 m, the edge of the 0.8 m inflation, so it stays traversable; "poor foothold" 0.5 gets 1.6 m; with
2 m all vegetation sat at 0.5 m and the follower avoided the whole front region), ``front_rear = 1 m``
(half the Ghost's 0.85 m length + its 0.27 m inscribed radius + a margin: the GSplat decision covers
the footprint, so the LiDAR's view of the foliage being pushed through, lethal, stays behind it),
``fill_unknown = 1 m`` (about the depth of vegetation the camera cannot see into), ``lethal_min_size``
off (see its attribute), ``lethal_min_height = 0.1 m`` with ``lethal_support_radius = 0.3 m`` (on everywhere: ground-level
"obstacle" pixels alone never make a lethal cell), ``lethal_threshold = 0.9``
(obstacles are segmented at cost 1; the optimisation blurs them a little). Lethal obstacles just
outside the grid are not seen, so distances near the grid border are upper bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from splatblox_ros.core.checks import check_choice, check_range
from splatblox_ros.core.esdf.distance import signed_distance
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.traversability.ground import GroundModel
from splatblox_ros.core.traversability.region import FrontRegion

try:  # the exact EDT of the `edt` package is ~3x faster than scipy's; scipy is the fallback.
    import edt as _edt
except ImportError:  # pragma: no cover - exercised only where the wheel is missing
    _edt = None


@dataclass(frozen=True)
class TraversabilityConfig:
    """Settings of the cost-volume ESDF.

    Attributes:
        front_width: width of the front region F [m], (0, 100]; the paper's 8 m.
        front_depth: depth of F ahead of the robot [m], (0, 100]; 2 m is the paper's minimum.
        front_rear: extent of F behind base_link [m], [0, 10]; 0 is the paper's region, a positive value
            keeps the GSplat decision under the robot's own footprint (the map remembers those cells);
            the fusion's ``front_rear`` must match.
        resolution: grid cell size [m], [0.01, 1]; the paper's 5 cm.
        height_min: lowest counted point above the local ground [m], [-2, 2] (below 0: keep the ground).
        height_max: highest counted point above the local ground [m], [height_min, 10].
        min_opacity: points fainter than this are ignored [1], [0, 1].
        full_opacity: points at least this opaque count at their full cost, fainter ones weighted by
            o / full_opacity [1], (0, 1].
        d_max: distance given to a zero-cost cell by (1 - c) * d_max [m], (0, 1000].
        lethal_threshold: a cell whose cost reaches this is an obstacle [1], (0, 1].
        fill_holes: unknown cells within this distance of observed ones take their highest cost [m], [0, 1].
        fill_unknown: cells of F still unknown within this distance of an observed pliable cell take
            its cost [m], [0, 5] (0: off); about the depth of vegetation the camera cannot see into.
            Only pliable cells (cost in [``pliable_min_cost``, ``lethal_threshold``)) donate, and only to the unknown cells whose nearest observed cell they are (the unseen
            cells behind a rigid object's face are nearer to that face); with the scan given
            (``scan_xyz``), a cell is filled only if none of its scan returns stands higher than the
            top of the pliable points within ``fill_unknown`` plus ``fill_height_margin``. A rigid
            object taller than the vegetation in front of it (a trunk, a post, a wall behind grass)
            therefore stays unknown, and the LiDAR decides there. Left: a rigid object no taller than
            the vegetation round it, seen by neither sensor's unoccluded view, takes the vegetation's
            cost (the camera cannot see it either).
        fill_height_margin: how far a filled cell's scan returns may rise above the top of the pliable
            vegetation it is filled from [m], [0, 1].
        fill_speck_size: a patch of observed cells below ``pliable_min_cost`` (ground, or a wrong
            low cost) narrower than this square does not shadow ``fill_unknown`` [m], [0, 1] (0: every
            observed cell shadows; a binary opening, rounded to cells). Its cells keep their own cost
            (a gap between shrubs stays ground); only the unknown cells behind it may take the
            vegetation's cost. Without it a few cells of wrong or ground cost inside a shrub
            (segmentation noise, the ground seen through a gap) leave a wedge of its interior
            unknown, which the LiDAR calls lethal. Ground wider than this still shadows the unknown
            behind it, and lethal or unconfirmed cells always do (a hedge's seen face is a thin strip).
        lethal_min_size: lethal specks narrower than this are dropped [m], [0, 1] (0: off): lethal
            cells outside every square of lethal cells of this side (a binary opening, rounded to
            cells) take the nearest non-lethal cell's cost. A few lethal cells inside vegetation
            (mixed pixels at the silhouette of an object behind it) would close a passage; but a thin
            seen shell of a rigid object (the projected backend: one point layer) is dropped too, so
            it is off by default and used only with the GSplat volume (whose Gaussians give
            surfaces a thickness).
        lethal_min_height: lethal points at most this high above the local ground count only next to
            a raised obstacle [m], [0, 1] (0: off): such a point is dropped unless a lethal point higher
            than this lies within ``lethal_support_radius`` of its cell. A rigid obstacle stands up
            from the ground; a lethal-coloured patch of the ground itself (dark stones on gravel, a
            shadow on mulch, dark asphalt, which a colour segmenter calls obstacle) does not. The base
            of a real obstacle keeps its cost because its raised part is next to it, and a kerb or a
            log higher than this is raised itself. On by default (0.1 m): semantics may block what
            stands up from the ground, never the ground alone. The price: a ground hazard that only
            the semantics know of (water, a hole, a flat board) is not lethal; set 0 only where the
            segmenter is trusted to flag those.
        lethal_support_radius: how far from a raised lethal point a low lethal point still counts [m],
            [0, 2]; about the widest part of an obstacle below ``lethal_min_height``.
        raised_height: a scan return higher than this above the local ground stands up [m], [0, 2]
            (0: off); the LiDAR ESDF's obstacle band starts at the same 0.15 m (0.2 m until the
            simulated Ghost drove into rocks 0.20-0.22 m high, whose every return lay below it). With
            the scan given (``scan_xyz``: the pipeline passes its recent scans and the volume's own
            returns), a cell holding such a return is freed by the semantics only if the volume
            has pliable evidence at that height there (a point above ``raised_height`` whose cost
            reaches ``pliable_min_cost``); a non-lethal cell without it is unknown (NaN), so the fusion
            keeps the LiDAR's view: what the camera calls ground (a pedestrian in grey read as
            pavement, a guard rail read as gravel), could not classify (unknown pixels, the colour
            backend's unsure ones) or did not see is never freed by the ground under it. And
            a lethal cell needs a scan return higher than ``lethal_min_height`` in it, else it is
            unknown too: semantics block only what the LiDAR sees standing (the spread of a Gaussian
            past an obstacle's returns is not an obstacle; the LiDAR ESDF decides there).
        pliable_min_cost: the lowest cost of pliable vegetation [1], [0, 1]: with the segmentation's
            classes (ground at most 0.5, high resistance 0.75, obstacle 1) 0.6 lets only vegetation
            free a standing return, as the paper intends; a label-cost table whose pliable classes
            cost less (the simulator's ground-truth 0.35-0.5) needs its own value (0: any class).
        edt_backend: "edt" (the `edt` package) or "scipy".
    """

    front_width: float = 8.0
    front_depth: float = 4.0
    front_rear: float = 1.0
    resolution: float = 0.05
    height_min: float = -0.15
    height_max: float = 1.5
    min_opacity: float = 0.05
    full_opacity: float = 0.5
    d_max: float = 3.2
    lethal_threshold: float = 0.9
    fill_holes: float = 0.05
    fill_unknown: float = 1.0
    fill_height_margin: float = 0.1
    fill_speck_size: float = 0.3
    lethal_min_size: float = 0.0
    lethal_min_height: float = 0.1
    lethal_support_radius: float = 0.3
    raised_height: float = 0.15
    pliable_min_cost: float = 0.6
    edt_backend: str = "edt"

    def __post_init__(self) -> None:
        check_range("front_width", self.front_width, 1e-3, 100.0, unit="m")
        check_range("front_depth", self.front_depth, 1e-3, 100.0, unit="m")
        check_range("front_rear", self.front_rear, 0.0, 10.0, unit="m")
        check_range("resolution", self.resolution, 0.01, 1.0, unit="m")
        check_range("height_min", self.height_min, -2.0, 2.0, unit="m")
        check_range("height_max", self.height_max, self.height_min, 10.0, unit="m")
        check_range("min_opacity", self.min_opacity, 0.0, 1.0)
        check_range("full_opacity", self.full_opacity, 1e-6, 1.0)
        check_range("d_max", self.d_max, 1e-3, 1000.0, unit="m")
        check_range("lethal_threshold", self.lethal_threshold, 1e-6, 1.0)
        check_range("fill_holes", self.fill_holes, 0.0, 1.0, unit="m")
        check_range("fill_unknown", self.fill_unknown, 0.0, 5.0, unit="m")
        check_range("fill_height_margin", self.fill_height_margin, 0.0, 1.0, unit="m")
        check_range("fill_speck_size", self.fill_speck_size, 0.0, 1.0, unit="m")
        check_range("lethal_min_size", self.lethal_min_size, 0.0, 1.0, unit="m")
        check_range("lethal_min_height", self.lethal_min_height, 0.0, 1.0, unit="m")
        check_range("lethal_support_radius", self.lethal_support_radius, 0.0, 2.0, unit="m")
        check_range("raised_height", self.raised_height, 0.0, 2.0, unit="m")
        check_range("pliable_min_cost", self.pliable_min_cost, 0.0, 1.0)
        check_choice("edt_backend", self.edt_backend, ("edt", "scipy"))

    @property
    def region(self) -> FrontRegion:
        return FrontRegion(width=self.front_width, depth=self.front_depth, rear=self.front_rear)


@dataclass
class TraversabilityGrids:
    """What one extraction produces (all on the same odom grid, rows ~ +y, cols ~ +x).

    Attributes:
        esdf: d_gs [m] float32, NaN unknown or outside F; ``z`` = ground height under the robot.
        cost: cell cost in [0, 1] float32, NaN unknown or outside F.
        in_region: [rows, cols] bool, cell centre inside F.
        points_used: how many points fell in the grid and the height band.
    """

    esdf: Grid2D
    cost: Grid2D
    in_region: np.ndarray
    points_used: int


def euclidean_distance(mask: np.ndarray, resolution: float, backend: str = "edt") -> np.ndarray:
    """Exact distance [m] from each True cell to the nearest False cell centre (0 at False cells).

    Args:
        mask: [rows, cols] bool.
    Returns:
        [rows, cols] float32; +inf everywhere when the mask has no False cell.
    """
    mask = np.ascontiguousarray(mask, dtype=bool)
    if mask.all():
        return np.full(mask.shape, np.inf, dtype=np.float32)
    if backend == "edt" and _edt is not None:
        return _edt.edt(mask, anisotropy=(resolution, resolution), black_border=False, parallel=1).astype(np.float32)
    return (ndimage.distance_transform_edt(mask) * resolution).astype(np.float32)


def signed_distance_to_lethal(lethal: np.ndarray, resolution: float, backend: str = "edt") -> np.ndarray:
    """Signed distance [m] to the lethal cells (see the module docstring for the convention).

    Args:
        lethal: [rows, cols] bool, obstacle cells.
    Returns:
        [rows, cols] float32: > 0 outside obstacles, 0 on their boundary cells, < 0 deeper inside;
        +inf everywhere without any lethal cell.
    """
    if not lethal.any():
        return np.full(lethal.shape, np.inf, dtype=np.float32)
    if backend == "edt":
        # the LiDAR ESDF's exact signed EDT (inside: minus the distance to the nearest free cell),
        # shifted by one cell inside so that an obstacle's boundary cell reads 0
        d = signed_distance(lethal, resolution)
        return np.where(lethal, d + np.float32(resolution), d).astype(np.float32)
    outside = euclidean_distance(~lethal, resolution, backend)
    inside = euclidean_distance(lethal, resolution, backend)
    return np.where(lethal, resolution - inside, outside).astype(np.float32)


def cell_costs(rows: np.ndarray, cols: np.ndarray, cost: np.ndarray, weight: np.ndarray,
               shape: tuple[int, int]) -> np.ndarray:
    """Weighted maximum cost per cell, ``max_i(w_i c_i)``; NaN for cells without points.

    Args:
        rows, cols: [M] int cell indices (inside the grid).
        cost: [M] float in [0, 1].
        weight: [M] float in [0, 1], the points' opacity weights.
    Returns:
        [rows, cols] float32.
    """
    flat = np.asarray(rows, dtype=np.intp) * shape[1] + np.asarray(cols, dtype=np.intp)
    return _cell_costs_flat(flat, np.asarray(weight) * np.asarray(cost), shape)


def _cell_costs_flat(flat: np.ndarray, weighted_cost: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Per-cell maximum of ``weighted_cost`` [M] at flat cell indices [M]; NaN for cells without points."""
    n = shape[0] * shape[1]
    peak = np.full(n, np.nan, dtype=np.float32)
    seen = np.bincount(flat, minlength=n) > 0
    peak[seen] = 0.0
    np.maximum.at(peak, flat, weighted_cost.astype(np.float32))
    return peak.reshape(shape)


def opacity_weight(opacity: np.ndarray, full_opacity: float) -> np.ndarray:
    """[M] weights ``min(1, o / full_opacity)`` of points with opacity ``o`` in [0, 1]."""
    return np.minimum(1.0, np.asarray(opacity, dtype=np.float64) / full_opacity)


def fill_holes(cost: np.ndarray, radius_cells: int) -> np.ndarray:
    """Unknown (NaN) cells within ``radius_cells`` of observed cells take the highest neighbour cost."""
    if radius_cells <= 0:
        return cost
    unknown = np.isnan(cost)
    if not unknown.any() or unknown.all():
        return cost
    filled = ndimage.maximum_filter(np.where(unknown, -1.0, cost), size=2 * radius_cells + 1, mode="constant", cval=-1.0)
    out = cost.copy()
    take = unknown & (filled >= 0.0)
    out[take] = filled[take]
    return out


def fill_nearest(cost: np.ndarray, radius: float, resolution: float, below: float = np.inf) -> np.ndarray:
    """Unknown (NaN) cells within ``radius`` [m] of an observed cell whose cost is below ``below`` take
    the nearest such cell's cost.

    Args:
        cost: [rows, cols] float32 cell costs, NaN unknown.
        radius: [m] largest centre-to-centre distance to the observed cell copied.
        resolution: [m] cell size.
        below: only cells with a cost below this are copied (the lethal threshold keeps a rigid
            object's face from spreading into the unseen cells behind it: its own cells stay
            lethal, and the distance to them is kept by the EDT).
    Returns:
        [rows, cols] float32 (a copy where anything was filled).
    """
    unknown = np.isnan(cost)
    with np.errstate(invalid="ignore"):
        source = ~unknown & (cost < below)
    if radius <= 0 or not unknown.any() or not source.any():
        return cost
    dist, (ri, ci) = ndimage.distance_transform_edt(~source, return_indices=True)
    take = unknown & (dist * resolution <= radius + 1e-6)
    out = cost.copy()
    out[take] = cost[ri[take], ci[take]]
    return out


def drop_lethal_specks(cost: np.ndarray, threshold: float, size_cells: int) -> np.ndarray:
    """Lethal cells (cost >= ``threshold``) outside every ``size_cells`` square of lethal cells take the
    nearest non-lethal observed cell's cost (a binary opening of the lethal mask).

    Args:
        cost: [rows, cols] float32, NaN unknown.
        threshold: lethal cost.
        size_cells: square side [cells]; <= 1 returns ``cost``.
    Returns:
        [rows, cols] float32.
    """
    if size_cells <= 1:
        return cost
    with np.errstate(invalid="ignore"):
        lethal = cost >= threshold
    if not lethal.any():
        return cost
    speck = lethal & ~ndimage.binary_opening(lethal, structure=np.ones((size_cells, size_cells), bool))
    if not speck.any():
        return cost
    holed = np.where(speck, np.float32(np.nan), cost).astype(np.float32)
    filled = fill_nearest(holed, np.inf, 1.0, threshold)
    return np.where(speck & np.isfinite(filled), filled, cost).astype(np.float32)


def _unexplained_returns_unknown(c_cell: np.ndarray, cells: np.ndarray, h: np.ndarray, pliable: np.ndarray,
                                 cfg: TraversabilityConfig) -> np.ndarray:
    """``c_cell`` with the non-lethal cells that hold a raised scan return but no raised pliable
    evidence set unknown (``TraversabilityConfig.raised_height``).

    Args:
        c_cell: [rows, cols] float32 cell costs (NaN unknown).
        cells, h: [K] the scan returns' flat cell indices and heights above the ground (:func:`_scan_heights`).
        pliable: [rows * cols] bool, cells with a counted volume point higher than ``raised_height``
            whose cost reaches ``pliable_min_cost`` (``kernels.band_points``).
    """
    in_band = h <= cfg.height_max
    standing = np.zeros(c_cell.size, bool)
    standing[cells[(h > cfg.raised_height) & in_band]] = True
    raised = np.zeros(c_cell.size, bool)
    raised[cells[(h > cfg.lethal_min_height) & in_band]] = True
    with np.errstate(invalid="ignore"):
        lethal = c_cell >= cfg.lethal_threshold
    veto = ((standing & ~pliable).reshape(c_cell.shape) & ~lethal) | (lethal & ~raised.reshape(c_cell.shape))
    return np.where(veto, np.float32(np.nan), c_cell).astype(np.float32)


def disk_maximum_filter(a: np.ndarray, radius: int) -> np.ndarray:
    """``ndimage.maximum_filter(a, footprint=disk, mode="nearest")`` with the disk of the cells within
    ``radius`` cells (centre to centre) of the centre, for NaN-free ``a``.

    Each disk row is one run of cells, so the filter is the maximum over the rows of a horizontal
    running maximum of that row's length (built by doubling, shared by the rows of equal length),
    shifted into place: ~3 whole-array maxima per row instead of scipy's pass per disk cell.

    Args:
        a: [rows, cols] float array without NaN.
        radius: [cells] >= 0.
    Returns:
        [rows, cols] array of ``a``'s dtype.
    """
    rows, cols = a.shape
    # per disk row dy = -radius..radius, the last column dx >= 0 inside (rows are runs -half..half)
    half = (np.hypot(*np.mgrid[-radius : radius + 1, 0 : radius + 1]) <= radius).sum(axis=1) - 1
    big = np.pad(a, radius, mode="edge")  # scipy's "nearest": the edge value repeated
    lengths = sorted(set((2 * half + 1).tolist()))
    run = {1: big}  # run[n][:, c] = max(big[:, c : c + n])
    p = 1
    while 2 * p <= lengths[-1]:
        run[2 * p] = np.maximum(run[p][:, :-p], run[p][:, p:])
        p *= 2
    for n in lengths:
        if n not in run:
            q = 1 << (n.bit_length() - 1)
            run[n] = np.maximum(run[q][:, : run[q].shape[1] - (n - q)], run[q][:, n - q :])
    out = None
    for i, h in enumerate(half.tolist()):  # disk row i - radius covers columns -h..h
        win = run[2 * h + 1][i : i + rows, radius - h : radius - h + cols]
        out = win.copy() if out is None else np.maximum(out, win, out=out)
    return out


def fill_vegetation_interior(c_cell: np.ndarray, scan: tuple[np.ndarray, np.ndarray] | None,
                             flat: np.ndarray, height: np.ndarray, point_cost: np.ndarray,
                             cfg: TraversabilityConfig, rigid_unseen: np.ndarray | None = None) -> np.ndarray:
    """``c_cell`` with the unknown cells inside vegetation given the cost of the nearest observed cell
    within ``cfg.fill_unknown`` where that cell is pliable and the scan shows nothing in the unknown
    cell taller than its vegetation (``TraversabilityConfig.fill_unknown``, ``fill_height_margin``).

    Args:
        c_cell: [rows, cols] float32 cell costs (NaN unknown).
        scan: (cells, h) of the scan returns (:func:`_scan_heights`); None: no height check (only the
            nearest-cell rule).
        flat, height, point_cost: [M] the counted volume points' cells, heights above ground and costs
            (only the pliable ones, cost in [``pliable_min_cost``, ``lethal_threshold``), are read).
        rigid_unseen: [rows, cols] bool, unknown cells that the volume calls lethal but the scan does
            not confirm (``raised_height``'s rule): they stay unknown and count as observed, so the
            cells nearer to them than to vegetation stay unknown too. A hedge seen from outside stays
            the LiDAR's while the robot inside the shrubs beside it blinds the scan. None: none.
    Returns:
        [rows, cols] float32.
    """
    unknown = np.isnan(c_cell)
    if rigid_unseen is not None:
        unknown &= ~rigid_unseen
    if not unknown.any():
        return c_cell
    with np.errstate(invalid="ignore"):
        source = (c_cell >= cfg.pliable_min_cost) & (c_cell < cfg.lethal_threshold)
    if not source.any():
        return c_cell
    # the nearest-donor search looks through specks of ground cost
    unknown = unknown | ground_specks(c_cell, cfg)
    veg = (point_cost >= cfg.pliable_min_cost) & (point_cost < cfg.lethal_threshold)
    top = np.full(c_cell.size, cfg.raised_height, np.float32)  # [cells] top of the pliable points (a return below raised_height never stands)
    np.maximum.at(top, flat[veg], height[veg].astype(np.float32))
    r = int(np.ceil(cfg.fill_unknown / cfg.resolution))
    top = disk_maximum_filter(top.reshape(c_cell.shape), r)  # the vegetation's top nearby
    # The donor is the nearest observed cell of any kind, and it must be pliable: the unseen cells
    # behind a rigid object's face are nearer to that face than to the vegetation beside it.
    dist, (ri, ci) = ndimage.distance_transform_edt(unknown, return_indices=True)
    near = unknown & (dist * cfg.resolution <= cfg.fill_unknown + 1e-6) & source[ri, ci]
    if not near.any():
        return c_cell
    take = near
    if scan is not None:
        cells, h = scan
        in_band = np.isfinite(h) & (h <= cfg.height_max)
        scan_top = np.full(c_cell.size, -np.inf, np.float32)  # [cells] highest scan return above ground
        np.maximum.at(scan_top, cells[in_band], h[in_band].astype(np.float32))
        take = near & (scan_top.reshape(c_cell.shape) <= top[ri, ci] + cfg.fill_height_margin)
    take &= np.isnan(c_cell)  # the specks keep their own value
    out = c_cell.copy()
    out[take] = c_cell[ri[take], ci[take]]
    return out


def ground_specks(c_cell: np.ndarray, cfg: TraversabilityConfig) -> np.ndarray:
    """[rows, cols] bool: the observed cells below ``cfg.pliable_min_cost`` (ground, or a wrong low
    cost) outside every ``cfg.fill_speck_size`` square of such cells (a binary opening):
    ``fill_vegetation_interior`` looks through them (``TraversabilityConfig.fill_speck_size``)."""
    size = int(round(cfg.fill_speck_size / cfg.resolution))
    with np.errstate(invalid="ignore"):
        low = c_cell < cfg.pliable_min_cost  # NaN compares False
    if size <= 1 or not low.any():
        return np.zeros(c_cell.shape, bool)
    return low & ~ndimage.binary_opening(low, structure=np.ones((size, size), bool))


def _scan_heights(scan_xyz: np.ndarray, grid: Grid2D, ground_cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """([K] flat cell indices, [K] heights above the local ground [m]) of the scan returns inside the grid."""
    from splatblox_ros.core.traversability import kernels  # noqa: PLC0415 - numba only where the ESDF is built (the fusion imports this package)

    scan = np.ascontiguousarray(np.asarray(scan_xyz, dtype=np.float32).reshape(-1, 3))
    res = grid.resolution
    x0, y0 = grid.origin[0] - 0.5 * res, grid.origin[1] - 0.5 * res
    return kernels.scan_heights(scan, np.float32(x0), np.float32(y0), np.float32(1.0 / res), grid.rows, grid.cols,
                                ground_cells)


def cost_volume_esdf(xyz_odom: np.ndarray, cost: np.ndarray, opacity: np.ndarray, T_odom_base: np.ndarray,
                     ground: GroundModel, cfg: TraversabilityConfig,
                     scan_xyz: np.ndarray | None = None) -> TraversabilityGrids:
    """The traversability ESDF of the front region from cost-volume points.

    Args:
        xyz_odom: [M, 3] float, sampled Gaussian points, odom frame [m].
        cost: [M] float in [0, 1], each point's Gaussian cost (NaN points are ignored).
        opacity: [M] float in [0, 1], each point's Gaussian opacity.
        T_odom_base: 4x4 robot pose in odom (at the scan's stamp).
        ground: local ground height model (odom frame).
        cfg: settings.
        scan_xyz: [N, 3] float, LiDAR returns, odom frame [m] (the pipeline passes its recent scans and
            the volume's own returns, ``TraversabilityMapper._remember``); where one stands above
            ``cfg.raised_height``, only pliable evidence frees a cell (see the config). None: no check.
    Returns:
        :class:`TraversabilityGrids` on an axis-aligned odom grid covering F.
    """
    from splatblox_ros.core.traversability import kernels  # noqa: PLC0415 - numba only where the ESDF is built (the fusion imports this package)

    xyz = np.asarray(xyz_odom, dtype=np.float32).reshape(-1, 3)
    cost = np.asarray(cost, dtype=np.float32).reshape(-1)
    opacity = np.asarray(opacity, dtype=np.float32).reshape(-1)
    if not (len(xyz) == len(cost) == len(opacity)):
        raise ValueError(f"xyz, cost and opacity must have the same length, got {len(xyz)}, {len(cost)}, {len(opacity)}")
    region = cfg.region
    grid = region.bounding_grid(T_odom_base, cfg.resolution)
    in_region = region.grid_mask(grid, T_odom_base)
    robot_xy = np.asarray(T_odom_base, dtype=np.float64)[:2, 3].reshape(1, 2)
    z_slice = float(ground.height_at(robot_xy)[0])
    if not np.isfinite(z_slice):  # no ground known under the robot: the slice at the base height
        z_slice = float(np.asarray(T_odom_base)[2, 3])

    # One pass over the points (numba): grid, opacity, finite cost, height band; the ground once per
    # cell (at its centre), not per point: a few thousand lookups instead of ~10^6.
    res = cfg.resolution
    x0, y0 = grid.origin[0] - 0.5 * res, grid.origin[1] - 0.5 * res
    X, Y = grid.cell_centres()
    ground_cells = ground.height_at(np.stack([X.ravel(), Y.ravel()], axis=1)).astype(np.float32)
    pts = (np.ascontiguousarray(xyz), np.ascontiguousarray(cost), np.ascontiguousarray(opacity), np.float32(x0),
           np.float32(y0), np.float32(1.0 / res), grid.rows, grid.cols, np.float32(cfg.min_opacity), ground_cells,
           np.float32(cfg.height_min), np.float32(cfg.height_max), float(cfg.full_opacity))
    # flat, h, pcost: the counted points that are pliable vegetation (all that fill_vegetation_interior reads)
    split_low = cfg.lethal_min_height > 0
    n_used, flat, h, pcost, c_cell, pliable, raised, n_low, peak_low, pliable_low = kernels.band_points(
        *pts, float(cfg.lethal_threshold), np.float32(cfg.lethal_min_height), split_low, np.float32(cfg.raised_height),
        np.float32(cfg.pliable_min_cost), np.float32(cfg.lethal_threshold))
    if split_low and n_low.any():
        # The lethal_min_height rule: a lethal point at most that high counts only within
        # lethal_support_radius (Euclidean, centre to centre) of a cell holding a higher lethal point.
        radius_cells = int(round(cfg.lethal_support_radius / res))
        if not raised.any():
            near = raised
        elif radius_cells > 0:
            near = (ndimage.distance_transform_edt(~raised.reshape(grid.shape)) <= radius_cells + 1e-6).ravel()
        else:
            near = raised
        add = near & (n_low > 0)
        n_used += int(n_low[add].sum())
        c_cell = np.where(add, np.fmax(c_cell, peak_low), c_cell)
        pliable = pliable | (pliable_low & add)
    c_cell = c_cell.reshape(grid.shape)
    c_cell = fill_holes(c_cell, int(round(cfg.fill_holes / cfg.resolution)))
    scan = None if scan_xyz is None else _scan_heights(scan_xyz, grid, ground_cells)  # binned once for both rules
    rigid_unseen = None
    if scan is not None and cfg.raised_height > 0:  # before fill_unknown, whose own rule may give a vetoed cell a pliable neighbour's cost
        vetoed = _unexplained_returns_unknown(c_cell, *scan, pliable, cfg)
        with np.errstate(invalid="ignore"):
            rigid_unseen = (c_cell >= cfg.lethal_threshold) & np.isnan(vetoed)
        c_cell = vetoed
    if cfg.fill_unknown > 0:  # into F only (the grid's corners outside F keep their own evidence)
        c_cell = np.where(in_region, fill_vegetation_interior(c_cell, scan, flat, h, pcost, cfg, rigid_unseen), c_cell)
    c_cell = drop_lethal_specks(c_cell, cfg.lethal_threshold, int(round(cfg.lethal_min_size / cfg.resolution)))
    lethal = c_cell >= cfg.lethal_threshold  # NaN compares False: unknown is never an obstacle
    d_geo = signed_distance_to_lethal(lethal, cfg.resolution, cfg.edt_backend)
    with np.errstate(invalid="ignore"):
        d = np.minimum((1.0 - c_cell) * cfg.d_max, d_geo)
    d[~in_region] = np.nan
    c_out = c_cell.copy()
    c_out[~in_region] = np.nan
    return TraversabilityGrids(
        esdf=Grid2D(d.astype(np.float32), grid.origin, grid.resolution, z_slice),
        cost=Grid2D(c_out, grid.origin, grid.resolution, z_slice),
        in_region=in_region,
        points_used=n_used,
    )
