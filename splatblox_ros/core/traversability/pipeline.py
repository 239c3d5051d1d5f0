"""One mapper update, ROS-free: spawn, optimise, sample, ground, grid + ESDF.

:class:`TraversabilityMapper` is the algorithm object of the ``gsplat_mapper`` node (the node only
converts messages, looks up poses and publishes), and what bag replays and benchmarks call directly.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.checks import check_choice, check_range
from splatblox_ros.core.esdf.ground import GroundConfig, estimate_ground
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.transforms import apply, invert
from splatblox_ros.core.traversability.cost_esdf import TraversabilityConfig, TraversabilityGrids, cost_volume_esdf
from splatblox_ros.core.traversability.ground import FlatGround, GridGround, GroundModel
from splatblox_ros.core.traversability.volume import BACKENDS, CostVolume, occluded_in_view


@dataclass(frozen=True)
class MapperConfig:
    """Settings of one mapper update.

    Attributes:
        backend: cost volume, one of ``BACKENDS`` ("gsplat": the paper's Gaussian splats; "projected":
            LiDAR points painted with the cost image).
        sample_fraction: share of ``samples_per_gaussian`` points drawn per Gaussian for the cost
            volume [1], [0, 1]; 0 = Gaussian means only (the paper's ablation).
        ground_memory: keep the previous ground estimate as a prior (covers the LiDAR's blind ring
            around the robot from earlier scans).
        ground_margin: border around the front region that the ground estimate covers [m], [0, 20].
        occlusion_check: drop the scan points that the camera cannot see (behind other scan points in
            the image, see ``volume.occluded_in_view``) before they are painted with a cost.
        occlusion_cell_deg: coarse image cell of the occlusion test [deg], [0.05, 20].
        occlusion_margin: depth tolerance of the occlusion test [m], [0, 10]; at least 50 % of the depth.
        scan_memory: how many recent scans the standing-return checks of the ESDF use [count], [1, 100]
            (``TraversabilityConfig.raised_height``) besides the volume's own returns: the volume
            remembers obstacles the latest scan misses between its beams, so one scan alone would
            mark them unknown.
        cost_median_px: median filter of the cost image over a square of this many pixels before it
            is painted on the scan [px], 0, 1 (off) or odd in [3, 15]: removes specks of a wrong
            cost smaller than about half the square, high ones (a weight-free segmenter's isolated
            "obstacle" pixels on gravel, which the cell maximum would turn into lethal cells) and low
            ones alike, and keeps larger objects' costs and straight outlines (corners are rounded by
            a pixel). A median rather than a grey opening: under per-pixel class noise an opening's
            erosion takes each square's lowest cost, so a shrub or a rock with 30 % of its pixels
            wrong comes out mostly ground-cost (docs/gsplat_mapper.md has the figures). Unknown
            pixels (NaN) stay unknown and take no part: a known pixel takes the median of the known
            costs of its square (``cost_filter.median_cost_image``).
    """

    backend: str = "gsplat"
    sample_fraction: float = 1.0
    ground_memory: bool = True
    ground_margin: float = 1.0
    occlusion_check: bool = True
    occlusion_cell_deg: float = 1.5
    occlusion_margin: float = 0.5
    cost_median_px: int = 3
    scan_memory: int = 10

    def __post_init__(self) -> None:
        check_choice("backend", self.backend, BACKENDS)
        check_range("sample_fraction", self.sample_fraction, 0, 1)
        check_range("ground_margin", self.ground_margin, 0, 20, unit="m")
        check_range("occlusion_cell_deg", self.occlusion_cell_deg, 0.05, 20, unit="deg")
        check_range("occlusion_margin", self.occlusion_margin, 0, 10, unit="m")
        check_range("cost_median_px", self.cost_median_px, 0, 15, unit="px", integer=True)
        if self.cost_median_px > 1 and self.cost_median_px % 2 == 0:
            raise ValueError(f"cost_median_px must be 0, 1 or odd (a centred square), got {self.cost_median_px}")
        check_range("scan_memory", self.scan_memory, 1, 100, integer=True)


@dataclass
class MapperUpdate:
    """The result of one update.

    Attributes:
        grids: the front-region ESDF and cost grids (odom).
        xyz, cost, opacity: the sampled cost-volume points ([M, 3] odom, [M], [M], float32).
        timings_ms: per stage: spawn, optimise, to_points, ground, grid_esdf, total [ms].
        iterations: optimisation iterations run.
        size: active primitives after the update.
        optimise_stop: why the optimisation stopped (the gsplat backend's ``OptimiseStats.stop``:
            "max_iterations", "budget", "no_budget", ...; "" for backends without one).
        optimise_next_ms: in an update that ran no iteration for lack of time, what the smallest one
            was predicted to need [ms] (``OptimiseStats.next_ms``); NaN otherwise.
    """

    grids: TraversabilityGrids
    xyz: np.ndarray
    cost: np.ndarray
    opacity: np.ndarray
    timings_ms: dict[str, float] = field(default_factory=dict)
    iterations: int = 0
    size: int = 0
    optimise_stop: str = ""
    optimise_next_ms: float = float("nan")


class TraversabilityMapper:
    """Cost volume + front-region ESDF. ``update`` per synchronised (scan, cost image) pair."""

    def __init__(self, volume: CostVolume, cfg: MapperConfig | None = None, trav: TraversabilityConfig | None = None,
                 ground: GroundConfig | None = None) -> None:
        self.volume = volume
        self.cfg = cfg or MapperConfig()
        self.trav = trav or TraversabilityConfig()
        self.ground_cfg = ground or GroundConfig()
        self._ground_prior: Grid2D | None = None
        self._recent: deque[np.ndarray] = deque(maxlen=self.cfg.scan_memory)  # recent scans near F, odom
        self.last_ground: GroundModel | None = None  # the ground model of the latest update
        self._warm_up()

    def _warm_up(self) -> None:
        """Load the numba kernels of one update (the cost image's median, ``cost_volume_esdf``'s
        point and scan passes) now, from numba's cache, rather than inside the first update: a
        first update that also loads them stalls for up to a second, and a node restarted beside a
        running graph would spend it while the graph is using both cores."""
        if self.cfg.cost_median_px > 1:
            from splatblox_ros.core.traversability.cost_filter import median_cost_image  # noqa: PLC0415 - numba

            median_cost_image(np.array([[0.5, np.nan], [0.5, 1.0]], np.float32), self.cfg.cost_median_px)
        xyz = np.array([[0.5, 0.0, 0.5], [1.0, 0.0, 0.05], [1.5, 0.0, 0.3]], np.float32)
        c = np.array([1.0, 0.2, 0.75], np.float32)
        cost_volume_esdf(xyz, c, np.ones(3, np.float32), np.eye(4), FlatGround(0.0), self.trav, scan_xyz=xyz)

    def estimate_ground(self, points_odom: np.ndarray, T_odom_base: np.ndarray) -> GroundModel:
        """Local ground over the front region (+ margin) from a scan (odom), with the previous estimate as prior.

        Uses the LiDAR ESDF core's estimator on its coarse lattice; cells with no ground support
        within its fill radius are NaN (points over them do not count).
        """
        corners = self.trav.region.corners(T_odom_base)
        lo = corners.min(axis=0) - self.cfg.ground_margin
        hi = corners.max(axis=0) + self.cfg.ground_margin
        spec = Grid2D.centred((lo + hi) / 2.0, hi[0] - lo[0], hi[1] - lo[1], self.ground_cfg.cell_size)
        pts = np.asarray(points_odom, dtype=np.float32).reshape(-1, 3)
        prior = self._ground_prior if self.cfg.ground_memory else None
        heights = estimate_ground(pts, spec, self.ground_cfg, prior=prior)
        self._ground_prior = heights
        return GridGround(heights)

    def _remember(self, points_odom: np.ndarray, T_odom_base: np.ndarray) -> np.ndarray:
        """The returns the ESDF's standing-return rules read: the scan's points over F's bounding box
        (+ 1 m), those of the previous ``scan_memory - 1`` scans, and the volume's own primitives there
        (``CostVolume.positions``: the returns it keeps, whatever their cost): [K, 3] float32, odom.

        The volume's part is the memory the scans lack: a low rock that the scans saw from afar lies
        inside the LiDAR's near blind ring once the robot is close (no beam reaches its height any
        more), while its Gaussians stay; without them its cells would be freed by the costs painted
        round it (docs/gsplat_mapper.md, "standing returns")."""
        corners = self.trav.region.corners(T_odom_base)
        lo, hi = corners.min(axis=0) - 1.0, corners.max(axis=0) + 1.0

        def near(p: np.ndarray) -> np.ndarray:
            p = np.asarray(p, dtype=np.float32).reshape(-1, 3)
            return p[(p[:, 0] >= lo[0]) & (p[:, 0] <= hi[0]) & (p[:, 1] >= lo[1]) & (p[:, 1] <= hi[1])]

        self._recent.append(near(points_odom))
        return np.concatenate([*self._recent, near(self.volume.positions())])

    def update(self, points_odom: np.ndarray, scan_stamp_ns: int, T_odom_base: np.ndarray, cost_image: np.ndarray,
               camera: CameraModel, T_odom_cam: np.ndarray, ground: GroundModel | None = None,
               confidence_image: np.ndarray | None = None) -> MapperUpdate:
        """Integrate one pair and extract the ESDF.

        Args:
            points_odom: [N, 3] float32 LiDAR scan in odom (transformed with the scan stamp's pose).
            scan_stamp_ns: the scan's stamp [ns].
            T_odom_base: robot pose at the scan stamp (4x4).
            cost_image: [H, W] float32 cost in [0, 1], NaN unknown, at the camera's resolution.
            camera: camera model of the cost image.
            T_odom_cam: camera optical frame pose at the image stamp (4x4).
            ground: ground model to use; None estimates it from the scan.
            confidence_image: [H, W] float32 in [0, 1], the segmentation's per-pixel confidence (the
                ``traversability/confidence_image`` topic), the weight of each pixel's cost as evidence
                in the volume; None: every pixel counts fully.
        """
        t0 = time.perf_counter()
        timings: dict[str, float] = {}
        points_paint = np.asarray(points_odom, dtype=np.float32).reshape(-1, 3)
        if self.cfg.cost_median_px > 1:
            from splatblox_ros.core.traversability.cost_filter import median_cost_image  # noqa: PLC0415 - numba

            cost_image = median_cost_image(cost_image, self.cfg.cost_median_px)
        if self.cfg.occlusion_check:
            hidden = occluded_in_view(apply(invert(T_odom_cam), points_paint), camera, self.cfg.occlusion_cell_deg,
                                      self.cfg.occlusion_margin)
            points_paint = points_paint[~hidden]
        if confidence_image is not None:
            confidence_image = np.asarray(confidence_image, dtype=np.float32)
            if confidence_image.shape != cost_image.shape:
                raise ValueError(f"confidence image is {confidence_image.shape[1]}x{confidence_image.shape[0]}, "
                                 f"the cost image {cost_image.shape[1]}x{cost_image.shape[0]}")
            confidence_image = np.clip(np.nan_to_num(confidence_image, nan=0.0), 0.0, 1.0)
        self.volume.integrate(points_paint, scan_stamp_ns, cost_image, camera, T_odom_cam, weight_image=confidence_image)
        t1 = time.perf_counter()
        timings["spawn"] = 1e3 * (t1 - t0)
        iterations = self.volume.optimise(None)  # the backend's own budget (gsplat.update_budget_s)
        t2 = time.perf_counter()
        timings["optimise"] = 1e3 * (t2 - t1)
        xyz, cost, opacity = self.volume.sample_points(self.cfg.sample_fraction)
        t3 = time.perf_counter()
        timings["to_points"] = 1e3 * (t3 - t2)
        if ground is None:
            ground = self.estimate_ground(points_odom, T_odom_base)
        self.last_ground = ground
        t4 = time.perf_counter()
        timings["ground"] = 1e3 * (t4 - t3)
        grids = cost_volume_esdf(xyz, cost, opacity, T_odom_base, ground, self.trav,
                                 scan_xyz=self._remember(points_odom, T_odom_base))
        t5 = time.perf_counter()
        timings["grid_esdf"] = 1e3 * (t5 - t4)
        timings["total"] = 1e3 * (t5 - t0)
        last = getattr(self.volume, "last_optimise", None)
        return MapperUpdate(grids, xyz, cost, opacity, timings, int(iterations or 0), int(self.volume.size),
                            getattr(last, "stop", ""), float(getattr(last, "next_ms", float("nan"))))


__all__ = ["FlatGround", "GroundConfig", "MapperConfig", "MapperUpdate", "TraversabilityMapper"]
