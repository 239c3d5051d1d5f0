"""Rolling 360-degree 2D ESDF from LiDAR alone: the CPU counterpart of nvblox's LiDAR ESDF.

One object, one entry method (``LidarEsdfMapper.integrate``), a typed config. Per scan:

1. **Points to odom.** Range-gated (``min_range`` drops the robot's own body), transformed with
   the pose at the scan stamp, or with per-point times and pose knots (``deskew``).
2. **Re-centre.** The map is a window of ``size_x`` x ``size_y`` metres on the odom lattice
   (cell centres at ``(i + 0.5) * resolution``), moved in whole ground cells when the sensor is
   more than ``recenter_distance`` from its centre; the overlap is kept.
3. **Ground.** ``estimate_ground_coarse`` (slope-tolerant local ground height field) with the
   map's ground so far as prior; the map's ground is a running mean per coarse cell.
4. **Classify.** Height above local ground: ``[min_obstacle_height, max_obstacle_height]`` is
   obstacle (the band from the robot preset: a few cm above ground up to the robot's height
   plus a margin); below is ground/traversable; above is overhang and ignored.
5. **Integrate with free-space clearing (log-odds).** Every obstacle point's cell gets a hit.
   Space the beams crossed is cleared per azimuth sector: in each of ``azimuth_bins`` sectors
   around the sensor, cells closer than ``min(farthest ground/obstacle return, nearest obstacle
   return) - clear_margin`` get a miss (the 2D projection of ray casting, as Nav2's obstacle
   layer does it, vectorised over cells with a precomputed polar table instead of walking
   32k rays). Log-odds are clamped so an obstacle that left the scene is cleared within
   ``ceil(log_odds_max / -log_odds_miss)`` scans (4 with the defaults).
6. **ESDF on demand.** ``esdf()`` runs the exact signed EDT (``signed_distance``) on the
   occupied cells (reused when neither the obstacles nor the window changed); never-observed
   cells are NaN.

Frames: everything the mapper returns is in ``odom``; ``Grid2D`` conventions (row ~ +y,
col ~ +x, origin = centre of cell (0, 0)).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.esdf.deskew import deskew
from splatblox_ros.core.esdf.distance import signed_distance
from splatblox_ros.core.esdf.ground import (
    GroundConfig,
    GroundEstimate,
    _f32_from_sort_key,
    _f32_sort_key,
    _fill_nearest,
    bilinear,
    estimate_ground_coarse,
    fill_ground,
    upsample,
)
from splatblox_ros.core.grid import Grid2D


@dataclass(frozen=True)
class LidarEsdfConfig:
    """LiDAR ESDF parameters (lengths in metres).

    Attributes:
        size_x, size_y: [m] extent of the rolling window (40 m x 40 m).
        resolution: [m] cell size (5 cm).
        recenter_distance: [m] sensor offset from the window centre that triggers a re-centre.
        min_range, max_range: [m] points outside this range from the sensor are dropped
            (``min_range`` removes returns from the robot itself).
        min_obstacle_height: [m] lowest obstacle height above the local ground.
        max_obstacle_height: [m] highest; 0 = the robot preset's height + ``height_margin``.
        height_margin: [m] added to the robot height when ``max_obstacle_height`` is 0.
        azimuth_bins: [1] sectors of the free-space clearing.
        clear_erode_bins: [1] a sector's clearing range is the minimum over this many
            neighbouring sectors on each side (keeps clearing from grazing obstacle edges).
        clear_block_points: [1] a sector is cleared up to its k-th nearest obstacle return
            (k = this), so one stray return (dust, a reflection off the robot) does not blind
            a whole sector.
        clear_margin: [m] cells this close to a sector's first return are not cleared.
        clear_max_range: [m] no clearing beyond this range from the sensor.
        log_odds_hit, log_odds_miss: [1] log-odds update of a hit (> 0) and of a miss (< 0).
        log_odds_min, log_odds_max: [1] clamping bounds.
        occupied_threshold: [1] cells with log-odds above it are obstacles.
        ground_weight_max: [scans] the ground map's running mean saturates at this many scans.
        edt_threads: [1] threads of the distance transform.
        deskew_knots: [1] pose knots per scan for motion compensation.
        ground: the local ground estimator's parameters.
    """

    size_x: float = 40.0
    size_y: float = 40.0
    resolution: float = 0.05
    recenter_distance: float = 2.0
    min_range: float = 0.5
    max_range: float = 60.0
    min_obstacle_height: float = 0.15
    max_obstacle_height: float = 0.0
    height_margin: float = 0.5
    azimuth_bins: int = 720
    clear_erode_bins: int = 1
    clear_block_points: int = 2
    clear_margin: float = 0.1
    clear_max_range: float = 30.0
    log_odds_hit: float = 0.85
    log_odds_miss: float = -0.5
    log_odds_min: float = -2.0
    log_odds_max: float = 2.0
    occupied_threshold: float = 0.0
    ground_weight_max: float = 5.0
    edt_threads: int = 1
    deskew_knots: int = 8
    ground: GroundConfig = field(default_factory=GroundConfig)

    def __post_init__(self) -> None:
        check_range("resolution", self.resolution, 0.0, 5.0, lo_open=True)
        check_range("size_x", self.size_x, self.resolution, 2000.0)
        check_range("size_y", self.size_y, self.resolution, 2000.0)
        check_range("recenter_distance", self.recenter_distance, 0.0, min(self.size_x, self.size_y) / 4.0)
        check_range("min_range", self.min_range, 0.0, 100.0)
        check_range("max_range", self.max_range, self.min_range, 10000.0, lo_open=True)
        check_range("min_obstacle_height", self.min_obstacle_height, 0.0, 10.0)
        if self.max_obstacle_height != 0.0:
            check_range("max_obstacle_height", self.max_obstacle_height, self.min_obstacle_height, 100.0, lo_open=True)
        check_range("height_margin", self.height_margin, 0.0, 10.0)
        check_range("azimuth_bins", self.azimuth_bins, 8, 32767)
        check_range("clear_erode_bins", self.clear_erode_bins, 0, 16)
        check_range("clear_block_points", self.clear_block_points, 1, 1000)
        check_range("clear_margin", self.clear_margin, 0.0, 10.0)
        check_range("clear_max_range", self.clear_max_range, 0.0, 10000.0)
        check_range("log_odds_hit", self.log_odds_hit, 0.0, 20.0, lo_open=True)
        check_range("log_odds_miss", self.log_odds_miss, -20.0, 0.0, hi_open=True)
        check_range("log_odds_max", self.log_odds_max, 0.0, 100.0, lo_open=True)
        check_range("log_odds_min", self.log_odds_min, -100.0, 0.0)
        check_range("occupied_threshold", self.occupied_threshold, self.log_odds_min, self.log_odds_max)
        check_range("ground_weight_max", self.ground_weight_max, 1.0, 1e6)
        check_range("edt_threads", self.edt_threads, 1, 64)
        check_range("deskew_knots", self.deskew_knots, 2, 64)
        k = self.ground.cell_size / self.resolution
        if abs(k - round(k)) > 1e-6 or round(k) < 1:
            raise ValueError(
                f"ground.cell_size must be a whole multiple (>= 1) of resolution={self.resolution} m, "
                f"got {self.ground.cell_size}"
            )
        for name, size in (("size_x", self.size_x), ("size_y", self.size_y)):
            n = size / self.ground.cell_size
            if abs(n - round(n)) > 1e-6:
                raise ValueError(f"{name} must be a whole multiple of ground.cell_size={self.ground.cell_size} m, got {size}")

    def for_robot(self, robot_height: float) -> LidarEsdfConfig:
        """This config with ``max_obstacle_height`` resolved from the robot's height when it is 0."""
        if self.max_obstacle_height != 0.0:
            return self
        return replace(self, max_obstacle_height=float(robot_height) + self.height_margin)


@dataclass
class IntegrationStats:
    """What one ``integrate`` call did.

    Attributes:
        n_points: points used (finite, in range); n_obstacle / n_ground / n_overhang: their classes.
        n_hit_cells / n_cleared_cells: cells that got a hit / a miss.
        reset: the map was cleared first (time went backwards).
        recentred: the window moved.
        timings_ms: stage -> milliseconds.
    """

    n_points: int = 0
    n_obstacle: int = 0
    n_ground: int = 0
    n_overhang: int = 0
    n_hit_cells: int = 0
    n_cleared_cells: int = 0
    reset: bool = False
    recentred: bool = False
    timings_ms: dict[str, float] = field(default_factory=dict)


def _kth_smallest_per_bin(bins: np.ndarray, values: np.ndarray, nbins: int, k: int) -> np.ndarray:
    """[nbins] float32: the k-th smallest value per bin (k >= 1), inf where a bin has fewer than k.

    ``values`` finite; bins in ``[0, nbins)``. For k > 1 the (bin, value) pairs are sorted as one
    int64 key each (``_f32_sort_key``), which orders them exactly as a lexicographic sort would
    and needs no permutation.
    """
    out = np.full(nbins, np.inf, dtype=np.float32)
    if len(bins) == 0:
        return out
    v = np.asarray(values, dtype=np.float32)  # rounding is monotone: the k-th smallest commutes with it
    if k == 1:  # in float64 (exact, and numpy's minimum.at is many times faster on it)
        out64 = np.full(nbins, np.inf)
        np.minimum.at(out64, bins, v.astype(np.float64))
        return out64.astype(np.float32)
    key = np.sort((bins.astype(np.int64) << 32) | _f32_sort_key(v))
    sb = key >> 32
    first = np.searchsorted(sb, np.arange(nbins), side="left")
    count = np.searchsorted(sb, np.arange(nbins), side="right") - first
    ok = count >= k
    out[ok] = _f32_from_sort_key(key[first[ok] + k - 1])
    return out


def _shift(a: np.ndarray, dr: int, dc: int, fill) -> np.ndarray:
    """``out[r, c] = a[r + dr, c + dc]`` where that exists, ``fill`` elsewhere."""
    rows, cols = a.shape
    out = np.full_like(a, fill)
    if abs(dr) >= rows or abs(dc) >= cols:
        return out
    src_r = slice(max(dr, 0), rows + min(dr, 0))
    dst_r = slice(max(-dr, 0), rows + min(-dr, 0))
    src_c = slice(max(dc, 0), cols + min(dc, 0))
    dst_c = slice(max(-dc, 0), cols + min(-dc, 0))
    out[dst_r, dst_c] = a[src_r, src_c]
    return out


def _checked_pose(T_odom_lidar: np.ndarray) -> np.ndarray:
    """[4, 4] float64 ``T_odom_lidar``; ValueError unless it is a finite 4x4 matrix."""
    T = np.asarray(T_odom_lidar, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"T_odom_lidar must be a finite 4x4 transform, got shape {T.shape}")
    return T


def _in_range(pts: np.ndarray, min_range: float, max_range: float) -> np.ndarray:
    """[N] bool: finite points whose distance from the sensor is in ``[min_range, max_range]`` [m]."""
    r3 = np.sqrt(np.einsum("ij,ij->i", pts, pts))
    return np.isfinite(r3) & (r3 >= min_range) & (r3 <= max_range)


def _union_of_intervals(b: np.ndarray, ia: np.ndarray, ib: np.ndarray, nb: int, nrng: int) -> np.ndarray:
    """[nb, nrng + 1] bool: the (sector, range bin) pairs inside at least one interval ``[ia, ib)``
    of their sector (a difference array per sector); the last column is always False.

    Args:
        b: [M] int64 sectors in ``[0, nb)``; ia, ib: [M] int64 range bins, ``0 <= ia < ib <= nrng``.
    """
    width = nrng + 2
    diff = np.bincount(b * width + ia, minlength=nb * width)
    diff -= np.bincount(b * width + ib, minlength=nb * width)
    cleared = np.cumsum(diff.reshape(nb, width), axis=1)[:, : nrng + 1] > 0
    cleared[:, nrng] = False
    return cleared


class LidarEsdfMapper:
    """Rolling local 2D occupancy + ground map in ``odom`` and its signed distance field.

    Args:
        cfg: parameters; ``max_obstacle_height`` 0 needs ``robot_height``.
        robot_height: [m] the robot preset's height, used when ``cfg.max_obstacle_height`` is 0.
    """

    def __init__(self, cfg: LidarEsdfConfig = LidarEsdfConfig(), robot_height: float | None = None) -> None:
        if cfg.max_obstacle_height == 0.0:
            if robot_height is None:
                raise ValueError("max_obstacle_height is 0 (auto): pass robot_height (the robot preset's height)")
            cfg = cfg.for_robot(robot_height)
        self.cfg = cfg
        self._res = cfg.resolution
        self._k = int(round(cfg.ground.cell_size / cfg.resolution))
        self._cols = int(round(cfg.size_x / cfg.resolution))
        self._rows = int(round(cfg.size_y / cfg.resolution))
        self._ccols, self._crows = self._cols // self._k, self._rows // self._k
        self._n_range = int(math.ceil(cfg.clear_max_range / cfg.resolution))
        self._table: np.ndarray | None = None
        self._polar_table()  # built once here (about 0.1 s for 800 x 800), not on the first scan
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget everything (the window is placed again at the next scan)."""
        self._ix0: int | None = None  # lattice index (floor(x / res)) of column 0
        self._iy0: int | None = None
        self._logodds = np.zeros((self._rows, self._cols), dtype=np.float32)
        self._observed = np.zeros((self._rows, self._cols), dtype=bool)
        self._ground = np.full((self._crows, self._ccols), np.nan, dtype=np.float32)
        self._ground_w = np.zeros((self._crows, self._ccols), dtype=np.float32)
        self._last_stamp_ns: int | None = None
        self._sensor_xyz = np.zeros(3)
        self._esdf_cache: Grid2D | None = None
        self._ground_cache: Grid2D | None = None
        self._edt_occ: np.ndarray | None = None  # occupancy of the last distance transform
        self._edt_full: np.ndarray | None = None  # its distances (no NaN mask)
        self._edt_key: tuple | None = None  # window placement it was computed for
        self.last_ground: GroundEstimate | None = None

    @property
    def origin(self) -> tuple[float, float]:
        """(x, y) of cell (0, 0)'s centre in odom [m] (undefined before the first scan: (0, 0))."""
        if self._ix0 is None:
            return (0.0, 0.0)
        return ((self._ix0 + 0.5) * self._res, (self._iy0 + 0.5) * self._res)

    @property
    def shape(self) -> tuple[int, int]:
        return (self._rows, self._cols)

    @property
    def last_stamp_ns(self) -> int | None:
        return self._last_stamp_ns

    def _coarse_origin(self) -> tuple[float, float]:
        c = self._k * self._res
        return ((self._ix0 // self._k + 0.5) * c, (self._iy0 // self._k + 0.5) * c)

    # ------------------------------------------------------------------ window
    def _place(self, sx: float, sy: float) -> bool:
        """Place or move the window around the sensor; True when it moved."""
        k, res = self._k, self._res
        ix0 = int(math.floor((sx - 0.5 * self.cfg.size_x) / (k * res))) * k
        iy0 = int(math.floor((sy - 0.5 * self.cfg.size_y) / (k * res))) * k
        if self._ix0 is None:
            self._ix0, self._iy0 = ix0, iy0
            return False
        cx = (self._ix0 + 0.5 * self._cols) * res
        cy = (self._iy0 + 0.5 * self._rows) * res
        if max(abs(sx - cx), abs(sy - cy)) <= self.cfg.recenter_distance:
            return False
        dc, dr = ix0 - self._ix0, iy0 - self._iy0
        if dc == 0 and dr == 0:
            return False
        self._logodds = _shift(self._logodds, dr, dc, 0.0)
        self._observed = _shift(self._observed, dr, dc, False)
        self._ground = _shift(self._ground, dr // k, dc // k, np.nan)
        self._ground_w = _shift(self._ground_w, dr // k, dc // k, 0.0)
        self._ix0, self._iy0 = ix0, iy0
        return True

    def _polar_table(self) -> np.ndarray:
        """Flat (sector, range bin) index of every cell offset from the sensor cell, [(2R-1), (2C-1)] int32.

        Range bins are ``resolution`` wide; offsets beyond ``clear_max_range`` map to the
        always-False column ``n_range`` of their sector.
        """
        if self._table is None:
            dr = np.arange(-(self._rows - 1), self._rows, dtype=np.float32) * self._res
            dc = np.arange(-(self._cols - 1), self._cols, dtype=np.float32) * self._res
            dy, dx = np.meshgrid(dr, dc, indexing="ij")
            ridx = np.minimum(np.floor(np.hypot(dx, dy) / self._res), self._n_range).astype(np.int32)
            self._table = (self._azimuth_bin(dx, dy).astype(np.int32) * (self._n_range + 1) + ridx).astype(np.int32)
        return self._table

    def _azimuth_bin(self, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
        nb = self.cfg.azimuth_bins
        b = np.floor((np.arctan2(dy, dx) + np.pi) * (nb / (2.0 * np.pi))).astype(np.int64)
        return np.mod(b, nb)

    # ------------------------------------------------------------------ integrate
    def integrate(
        self,
        points_lidar: np.ndarray,
        T_odom_lidar: np.ndarray,
        stamp_ns: int,
        point_times_ns: np.ndarray | None = None,
        knot_times_ns: np.ndarray | None = None,
        T_odom_lidar_knots: np.ndarray | None = None,
    ) -> IntegrationStats:
        """Integrate one scan (the steps of the module docstring).

        Args:
            points_lidar: [N, 3] float32 points in the LiDAR frame [m]; NaN/inf rows are dropped.
            T_odom_lidar: [4, 4] float64 sensor pose at ``stamp_ns`` (the clearing origin).
            stamp_ns: scan stamp [ns]; earlier than the previous scan's resets the map.
            point_times_ns: optional [N] int64 absolute time of each point [ns] (motion compensation).
            knot_times_ns, T_odom_lidar_knots: optional [K] int64 and [K, 4, 4] sensor poses across
                the scan; with ``point_times_ns`` each point uses the pose at its own time.

        Returns:
            ``IntegrationStats``.
        """
        stats = IntegrationStats()
        tm = stats.timings_ms
        t0 = time.perf_counter()
        stamp_ns = int(stamp_ns)
        if self._last_stamp_ns is not None and stamp_ns < self._last_stamp_ns:
            self.reset()
            stats.reset = True
        T = _checked_pose(T_odom_lidar)
        p_odom = self._points_to_odom(points_lidar, T, point_times_ns, knot_times_ns, T_odom_lidar_knots)
        stats.n_points = len(p_odom)
        self._last_stamp_ns = stamp_ns
        self._sensor_xyz = T[:3, 3].copy()
        stats.recentred = self._place(float(T[0, 3]), float(T[1, 3]))
        tm["transform"] = (time.perf_counter() - t0) * 1e3

        t1 = time.perf_counter()
        est, h_cls = self._update_ground(p_odom)
        h, known, obstacle = self._classify(p_odom, est, h_cls, stats)
        tm["ground"] = (time.perf_counter() - t1) * 1e3

        t2 = time.perf_counter()
        self._update_occupancy(p_odom, h, known, obstacle, self._sensor_height(est, h_cls), stats)
        tm["occupancy"] = (time.perf_counter() - t2) * 1e3
        self._esdf_cache = None
        self._ground_cache = None
        tm["integrate_total"] = (time.perf_counter() - t0) * 1e3
        return stats

    def _points_to_odom(
        self,
        points_lidar: np.ndarray,
        T: np.ndarray,
        point_times_ns: np.ndarray | None,
        knot_times_ns: np.ndarray | None,
        T_odom_lidar_knots: np.ndarray | None,
    ) -> np.ndarray:
        """Step 1: [M, 3] float32 odom points of the finite returns within ``[min_range, max_range]``,
        each with the pose at its own time when the times and knots are all given, else with ``T``."""
        pts = np.asarray(points_lidar, dtype=np.float32).reshape(-1, 3)
        keep = _in_range(pts, self.cfg.min_range, self.cfg.max_range)
        pts = pts[keep]
        if point_times_ns is None or knot_times_ns is None or T_odom_lidar_knots is None:
            return (pts.astype(np.float64) @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
        times = np.asarray(point_times_ns, dtype=np.int64).reshape(-1)
        if len(times) != len(keep):
            raise ValueError(f"point_times_ns has {len(times)} entries for {len(keep)} points")
        return deskew(pts, times[keep], knot_times_ns, T_odom_lidar_knots)

    def _update_ground(self, p_odom: np.ndarray) -> tuple[GroundEstimate, np.ndarray]:
        """Step 3: this scan's ground (the map's ground as prior), fused into the map.

        Returns:
            The scan's estimate (also ``last_ground``) and its height field [crows, ccols] float32
            extended to every cell from the nearest known one, so that every point can be classified.
        """
        prior = np.where(self._ground_w > 0, self._ground, np.nan).astype(np.float32)
        est = estimate_ground_coarse(p_odom, self._coarse_origin(), self._ground.shape, self.cfg.ground, prior)
        self.last_ground = est
        self._fuse_ground(est)
        return est, _fill_nearest(est.height, np.isfinite(est.height), np.inf)

    def _fuse_ground(self, est: GroundEstimate) -> None:
        """Running mean (saturating at ``ground_weight_max`` scans) of the cells this scan saw ground in."""
        seen = est.n_ground >= self.cfg.ground.min_points
        seen &= np.isfinite(est.height)
        w = self._ground_w
        g_old = np.where(w > 0, self._ground, 0.0)
        w_new = np.minimum(w + 1.0, self.cfg.ground_weight_max)
        a = np.where(seen, 1.0 / np.maximum(w_new, 1.0), 0.0).astype(np.float32)
        a = np.where(w > 0, a, seen.astype(np.float32))
        g = np.where(seen, g_old + a * (est.height - g_old), self._ground)
        self._ground = g.astype(np.float32)
        self._ground_w = np.where(seen, w_new, w).astype(np.float32)

    def _classify(
        self, p_odom: np.ndarray, est: GroundEstimate, h_cls: np.ndarray, stats: IntegrationStats
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step 4: height above the local ground and the obstacle band; the class counts go to ``stats``.

        Returns:
            h: [N] float32 height above ground [m] (NaN unknown); known: [N] finite ``h``;
            obstacle: [N] points in ``[min_obstacle_height, max_obstacle_height]`` inside the window.
        """
        cfg = self.cfg
        h = p_odom[:, 2] - bilinear(h_cls, est.origin, est.cell_size, p_odom[:, :2])
        known = np.isfinite(h)
        obstacle = known & (h >= cfg.min_obstacle_height) & (h <= cfg.max_obstacle_height) & self._in_window(p_odom)
        stats.n_obstacle = int(obstacle.sum())
        stats.n_ground = int((known & (h < cfg.min_obstacle_height)).sum())
        stats.n_overhang = int((known & (h > cfg.max_obstacle_height)).sum())
        return h, known, obstacle

    def _in_window(self, p_odom: np.ndarray) -> np.ndarray:
        """[N] bool points inside the window. Beyond it the ground is extrapolated: such points may
        clear (up to the window's edge) but never mark."""
        x0, y0 = self.origin
        half = 0.5 * self._res
        return (
            (p_odom[:, 0] >= x0 - half) & (p_odom[:, 0] < x0 - half + self._cols * self._res)
            & (p_odom[:, 1] >= y0 - half) & (p_odom[:, 1] < y0 - half + self._rows * self._res)
        )

    def _sensor_height(self, est: GroundEstimate, h_cls: np.ndarray) -> float:
        """The sensor's height above its local ground [m] (0 where the ground is unknown)."""
        g_s = float(bilinear(h_cls, est.origin, est.cell_size, self._sensor_xyz[None, :2])[0])
        return float(self._sensor_xyz[2]) - g_s if np.isfinite(g_s) else 0.0

    def _update_occupancy(
        self, p_odom: np.ndarray, h: np.ndarray, known: np.ndarray, obstacle: np.ndarray, h_sensor: float,
        stats: IntegrationStats,
    ) -> None:
        """Step 5: hits at obstacle points; misses where beams crossed the obstacle band.

        Args:
            p_odom: [N, 3] points in odom; h: [N] height above local ground [m] (NaN unknown);
            known: [N] finite ``h``; obstacle: [N] obstacle points inside the window;
            h_sensor: sensor height above its local ground [m].
        """
        hit_flat = self._hit_cells(p_odom[obstacle])
        sr, sc = self._sensor_cell()
        cleared, reach = self._cleared_bins(p_odom[known], h[known], obstacle[known], h_sensor, sr, sc)
        miss = self._miss_cells(cleared, reach, sr, sc)
        self._apply_log_odds(hit_flat, miss, stats)

    def _hit_cells(self, p_obstacle: np.ndarray) -> np.ndarray:
        """Sorted flat indices of the cells holding an obstacle point (a mask, not np.unique: no sort)."""
        res, cols = self._res, self._cols
        col = np.floor(p_obstacle[:, 0] / res).astype(np.int64) - self._ix0
        row = np.floor(p_obstacle[:, 1] / res).astype(np.int64) - self._iy0
        hit_mask = np.zeros(self._rows * cols, dtype=bool)
        hit_mask[row * cols + col] = True
        return np.flatnonzero(hit_mask)

    def _sensor_cell(self) -> tuple[int, int]:
        """(row, col) of the sensor's cell in the window, the polar table's origin (may lie outside)."""
        sc = int(math.floor(self._sensor_xyz[0] / self._res)) - self._ix0
        sr = int(math.floor(self._sensor_xyz[1] / self._res)) - self._iy0
        return sr, sc

    def _cleared_bins(
        self, p_known: np.ndarray, h_known: np.ndarray, ob: np.ndarray, h_sensor: float, sr: int, sc: int
    ) -> tuple[np.ndarray, int | None]:
        """The (sector, range bin) cells the beams cleared, around the centre of the sensor's cell.

        Args:
            p_known: [M, 3] odom points of known height; h_known: [M] their heights above ground;
            ob: [M] which are obstacle points; h_sensor: sensor height above ground [m];
            sr, sc: the sensor's cell.

        Returns:
            [azimuth_bins, n_range + 1] bool cleared bins (the last column always False) and the
            farthest range bin any beam clears up to, None when none clears anything.
        """
        res = self._res
        ox, oy = (self._ix0 + sc + 0.5) * res, (self._iy0 + sr + 0.5) * res
        dx = p_known[:, 0] - ox
        dy = p_known[:, 1] - oy
        r2 = np.hypot(dx, dy)
        b = self._azimuth_bin(dx, dy)
        ia, ib = self._beam_intervals(r2, h_known, ob, h_sensor)
        # no clearing behind the nearest obstacle of a sector (nor of its neighbours): each
        # interval is cut at its sector's cap before it is accumulated
        ib = np.minimum(ib, self._sector_caps(b[ob], r2[ob])[b]).astype(np.int64)  # ib <= n_range: finite
        ok = ib > ia
        cleared = _union_of_intervals(b[ok], ia[ok], ib[ok], self.cfg.azimuth_bins, self._n_range)
        return cleared, (int(ib[ok].max()) if ok.any() else None)

    def _beam_intervals(
        self, r2: np.ndarray, hp: np.ndarray, ob: np.ndarray, h_sensor: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """[M] int64 range bins ``[ia, ib)`` each beam clears, both in ``[0, n_range]``.

        Each beam clears, in 2D, the part of its path where it runs below the band's top (height
        linear along the beam from the sensor's to the point's height above ground): a beam
        passing over a car at 1.3 m does not clear the car. A beam ending on an obstacle stops
        ``clear_margin`` short of it; one ending on the ground clears its own cell.

        Args:
            r2: [M] horizontal range of the points from the sensor cell's centre [m];
            hp: [M] their heights above ground [m]; ob: [M] obstacle points; h_sensor: [m].
        """
        cfg, res, nrng = self.cfg, self._res, self._n_range
        top = cfg.max_obstacle_height
        hs = np.float32(h_sensor)
        with np.errstate(divide="ignore", invalid="ignore"):
            if hs <= top:
                u_a = np.zeros_like(hp)
                u_b = np.where(hp <= top, 1.0, (top - hs) / (hp - hs))
            else:
                u_a = np.where(hp < top, (hs - top) / (hs - hp), 1.0)
                u_b = np.where(hp < top, 1.0, 0.0)
        end = np.where(u_b >= 1.0, np.where(ob, r2 - cfg.clear_margin, r2 + 0.5 * res), u_b * r2)
        ia = np.clip(np.ceil(u_a * r2 / res), 0, nrng).astype(np.int64)
        ib = np.clip(np.floor(end / res), 0, nrng).astype(np.int64)
        return ia, ib

    def _sector_caps(self, b_ob: np.ndarray, r_ob: np.ndarray) -> np.ndarray:
        """[azimuth_bins] float range bin per sector at which clearing stops: ``clear_margin`` before
        the ``clear_block_points``-th nearest obstacle return of the sector and of its
        ``clear_erode_bins`` neighbours on each side (inf where none).

        Args:
            b_ob: [K] sectors of the obstacle points; r_ob: [K] their ranges [m].
        """
        cfg = self.cfg
        near = _kth_smallest_per_bin(b_ob, r_ob, cfg.azimuth_bins, cfg.clear_block_points)
        e = cfg.clear_erode_bins
        if e > 0:
            near = np.stack([np.roll(near, s) for s in range(-e, e + 1)]).min(axis=0)  # 2e+1 shifted copies
        return np.floor(np.maximum(near - cfg.clear_margin, 0.0) / self._res)

    def _miss_cells(self, cleared: np.ndarray, reach: int | None, sr: int, sc: int) -> np.ndarray:
        """[rows, cols] bool cells whose (sector, range bin) from the sensor's cell was cleared.

        Nothing is missed when the sensor is outside the window or nothing was cleared; only the
        box of half-width ``reach`` around the sensor's cell is looked up.
        """
        rows, cols = self._rows, self._cols
        miss = np.zeros((rows, cols), dtype=bool)
        if reach is None or not (0 <= sr < rows and 0 <= sc < cols):
            return miss
        view = self._polar_table()[rows - 1 - sr : 2 * rows - 1 - sr, cols - 1 - sc : 2 * cols - 1 - sc]
        r_lo, r_hi = max(sr - reach, 0), min(sr + reach + 1, rows)
        c_lo, c_hi = max(sc - reach, 0), min(sc + reach + 1, cols)
        miss[r_lo:r_hi, c_lo:c_hi] = cleared.reshape(-1)[view[r_lo:r_hi, c_lo:c_hi]]
        return miss

    def _apply_log_odds(self, hit_flat: np.ndarray, miss: np.ndarray, stats: IntegrationStats) -> None:
        """Add the misses, then the hits (a cell hit this scan is not also missed), clamp, and mark
        the cells observed; the cell counts go to ``stats``."""
        cfg = self.cfg
        lo = self._logodds
        np.add(lo, cfg.log_odds_miss, out=lo, where=miss)
        lo_flat = lo.reshape(-1)
        miss_flat = miss.reshape(-1)
        lo_flat[hit_flat] += cfg.log_odds_hit - cfg.log_odds_miss * miss_flat[hit_flat]
        np.clip(lo, cfg.log_odds_min, cfg.log_odds_max, out=lo)
        self._observed |= miss
        self._observed.reshape(-1)[hit_flat] = True
        stats.n_hit_cells = int(len(hit_flat))
        stats.n_cleared_cells = int(np.count_nonzero(miss))

    # ------------------------------------------------------------------ outputs
    def occupied(self) -> np.ndarray:
        """[rows, cols] bool obstacle cells."""
        return (self._logodds > self.cfg.occupied_threshold) & self._observed

    def observed(self) -> np.ndarray:
        """[rows, cols] bool cells that have had a hit or a miss."""
        return self._observed.copy()

    def log_odds(self) -> Grid2D:
        """Occupancy log-odds, float32 (0 where never observed)."""
        return Grid2D(self._logodds.copy(), self.origin, self._res, self.slice_z())

    def obstacles(self) -> Grid2D:
        """uint8 [rows, cols]: 1 obstacle, 0 free, 255 never observed."""
        occ = np.where(self.occupied(), 1, 0).astype(np.uint8)
        occ[~self._observed] = 255
        return Grid2D(occ, self.origin, self._res, self.slice_z())

    def slice_z(self) -> float:
        """Height of the ESDF slice [m]: the map's ground under the sensor (the sensor's height when unknown)."""
        if self._ix0 is None:
            return 0.0
        g = bilinear(
            np.where(self._ground_w > 0, self._ground, np.nan), self._coarse_origin(), self._k * self._res,
            self._sensor_xyz[None, :2],
        )[0]
        return float(g) if np.isfinite(g) else float(self._sensor_xyz[2])

    def esdf(self) -> Grid2D:
        """Signed distance [m] float32 [rows, cols] (negative inside obstacles, NaN unobserved)."""
        if self._esdf_cache is None:
            occ = self.occupied()
            key = (self._ix0, self._iy0)
            if self._edt_key == key and self._edt_occ is not None and np.array_equal(occ, self._edt_occ):
                d = self._edt_full.copy()  # same obstacles, same window: the distances have not changed
            else:
                d = signed_distance(occ, self._res, None, self.cfg.edt_threads)
                self._edt_occ, self._edt_full, self._edt_key = occ, d.copy(), key
            d[~self._observed] = np.nan
            self._esdf_cache = Grid2D(d, self.origin, self._res, self.slice_z())
        return self._esdf_cache

    def ground(self) -> Grid2D:
        """Ground height [m] float32 per cell [rows, cols] of the observed cells, NaN elsewhere.

        The coarse ground map (cells where ground was seen and that hold no obstacle) is extended to the nearest seen cell
        within ``ground.fill_radius`` (beams reach the ground in rings), interpolated bilinearly
        to the fine cells and masked to the cells the occupancy map has observed.
        """
        if self._ground_cache is None:
            # cells holding an obstacle read high at its foot: fill them from their neighbours
            k = self._k
            blocked = self.occupied().reshape(self._crows, k, self._ccols, k).any(axis=(1, 3))
            seen = (self._ground_w > 0) & ~blocked
            h = fill_ground(self._ground, seen, self.cfg.ground.fill_radius / (self._k * self._res))
            est = GroundEstimate(h, seen, np.zeros(h.shape, np.int32), self._coarse_origin(), self._k * self._res)
            spec = Grid2D(np.empty((self._rows, self._cols), dtype=np.float32), self.origin, self._res)
            g = upsample(est, spec)
            g.data[~self._observed] = np.nan
            self._ground_cache = g
        return self._ground_cache

    def ground_coarse(self) -> Grid2D:
        """The ground map on its own lattice (``ground.cell_size``), NaN where never observed."""
        h = np.where(self._ground_w > 0, self._ground, np.nan).astype(np.float32)
        return Grid2D(h, self._coarse_origin(), self._k * self._res)
