"""Configuration of the closed-loop navigation benchmark (issue #9): one frozen dataclass per concern.

Units: metres, seconds, hertz. Every field is validated in ``__post_init__`` (a ``ValueError``
naming the field and its allowed range). The defaults are what ``splatblox-navbench`` runs and
what docs/benchmark.md reports; change them only through the CLI flags so a report always states
what produced it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from splatblox_ros.core.checks import check_range

METHODS = ("dwa", "lidar_esdf", "ours_means", "ours_all")
SHORT_RANGE = ("S1", "S2", "S3", "S4")
LONG_RANGE = ("L1", "L2")


@dataclass(frozen=True)
class TimingConfig:
    """How often each part of the pipeline runs in simulated time, and how long its output takes.

    A pipeline stage processes the newest input it has when it is free (older inputs are dropped,
    as the nodes do with keep-last-1 QoS); its output is available ``latency`` after it started,
    and it is busy until then. With ``measured_latency`` the latency is the wall time the stage
    took on this machine (the trial is then no longer deterministic); otherwise the fixed values
    below, which were measured on this CPU (docs/navbench.md says how) or, for the GSplat chain,
    the paper's whole-system rate.

    Attributes:
        control_rate_hz: [Hz] physics and controller rate (the MPPI follower's 20 Hz).
        lidar_rate_hz: [Hz] LiDAR scans and odometry.
        camera_rate_hz: [Hz] camera frames.
        lidar_columns: OS1 columns per scan (512 or 1024; both are real OS1-32 modes).
        camera_width, camera_height: [px] rendered camera resolution (segmented at this size).
        render_width, render_height: [px] GSplat keyframe / optimisation render size.
        lidar_esdf_latency_s: [s] LiDAR ESDF update (integrate + EDT + costmap).
        gsplat_latency_s: [s] segmentation + GSplat mapper update; 1 / 2.09 Hz = the paper's rate.
        fusion_latency_s: [s] ESDF fusion + costmap.
        dwa_latency_s: [s] scan -> DWA command.
        measured_latency: use each stage's measured wall time instead of the fixed latencies.
    """

    control_rate_hz: float = 20.0
    lidar_rate_hz: float = 10.0
    camera_rate_hz: float = 10.0
    lidar_columns: int = 512
    camera_width: int = 160
    camera_height: int = 120
    render_width: int = 80
    render_height: int = 60
    lidar_esdf_latency_s: float = 0.05
    gsplat_latency_s: float = 0.48
    fusion_latency_s: float = 0.02
    dwa_latency_s: float = 0.04
    measured_latency: bool = False

    def __post_init__(self) -> None:
        check_range("control_rate_hz", self.control_rate_hz, 1.0, 200.0, unit="Hz")
        for name in ("lidar_rate_hz", "camera_rate_hz"):
            r = getattr(self, name)
            check_range(name, r, 0.0, self.control_rate_hz, lo_open=True, unit="Hz")
            ticks = self.control_rate_hz / r
            if abs(ticks - round(ticks)) > 1e-6:
                raise ValueError(f"{name} must divide control_rate_hz={self.control_rate_hz} Hz, got {r}")
        if self.lidar_columns not in (512, 1024, 2048):
            raise ValueError(f"lidar_columns must be 512, 1024 or 2048, got {self.lidar_columns}")
        check_range("camera_width", self.camera_width, 16, 1920, unit="px")
        check_range("camera_height", self.camera_height, 12, 1440, unit="px")
        check_range("render_width", self.render_width, 16, 1920, unit="px")
        check_range("render_height", self.render_height, 12, 1440, unit="px")
        for name in ("lidar_esdf_latency_s", "gsplat_latency_s", "fusion_latency_s", "dwa_latency_s"):
            check_range(name, getattr(self, name), 0.0, 10.0, unit="s")

    @property
    def ticks_per_lidar(self) -> int:
        return int(round(self.control_rate_hz / self.lidar_rate_hz))

    @property
    def ticks_per_camera(self) -> int:
        return int(round(self.control_rate_hz / self.camera_rate_hz))


@dataclass(frozen=True)
class TrialConfig:
    """When a trial ends and how it is judged (the paper's metric definitions).

    Attributes:
        goal_tolerance: [m] the robot's centre this close to the final goal = reached.
        waypoint_tolerance: [m] an intermediate waypoint counts as visited this close.
        freeze_time_s: [s] stuck or oscillating this long = frozen (the paper's 10 s), judged on the
            robot's own motion, not on the distance to the goal (``metrics.FreezeMonitor``; a detour is
            not a freeze).
        stuck_radius: [m] stuck = every position of the window within this of its first one (standing,
            creeping slower than stuck_radius / freeze_time_s, turning in place), [0.05, 5].
        oscillation_ratio: oscillating = the path travelled in the window is at least this times the
            diameter of the region it stayed in (3: 1.5 round trips; a dead end and back is about 2),
            (1, 100].
        time_limit_s: [s] a trial ends unreached after ``time_limit_s`` + ``time_per_metre`` *
            straight-line distance (a timeout that is not a freeze is a failure, not a freeze).
        time_per_metre: [s/m] see above.
        stop_on_collision: end the trial at the first contact with a rigid object (it already
            failed; the simulator refuses the motion anyway).
    """

    goal_tolerance: float = 0.5
    waypoint_tolerance: float = 1.0
    freeze_time_s: float = 10.0
    stuck_radius: float = 0.5
    oscillation_ratio: float = 3.0
    time_limit_s: float = 30.0
    time_per_metre: float = 4.0
    stop_on_collision: bool = True

    def __post_init__(self) -> None:
        check_range("goal_tolerance", self.goal_tolerance, 0.05, 5.0, unit="m")
        check_range("waypoint_tolerance", self.waypoint_tolerance, 0.05, 10.0, unit="m")
        check_range("freeze_time_s", self.freeze_time_s, 0.5, 600.0, unit="s")
        check_range("stuck_radius", self.stuck_radius, 0.05, 5.0, unit="m")
        check_range("oscillation_ratio", self.oscillation_ratio, 1.0, 100.0, lo_open=True)
        check_range("time_limit_s", self.time_limit_s, 1.0, 10000.0, unit="s")
        check_range("time_per_metre", self.time_per_metre, 0.0, 100.0, unit="s/m")

    def time_limit(self, straight_line_m: float) -> float:
        """[s] simulated time allowed for a mission of ``straight_line_m`` metres."""
        return self.time_limit_s + self.time_per_metre * straight_line_m


@dataclass(frozen=True)
class CorruptionConfig:
    """Segmentation corrupted on purpose (the robustness table).

    Attributes:
        flip_fraction: share of pixels whose class is replaced by a uniformly random other class, [0, 1].
        blur_px: [px] class boundaries smeared: each pixel within this many pixels of a boundary takes
            the class of a random pixel within that radius (0 = off), [0, 50].
        seed: random stream of the corruption.
    """

    flip_fraction: float = 0.0
    blur_px: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        check_range("flip_fraction", self.flip_fraction, 0.0, 1.0)
        check_range("blur_px", self.blur_px, 0, 50, unit="px")

    @property
    def active(self) -> bool:
        return self.flip_fraction > 0 or self.blur_px > 0

    def label(self) -> str:
        parts = []
        if self.flip_fraction > 0:
            parts.append(f"flip {100 * self.flip_fraction:.0f}%")
        if self.blur_px > 0:
            parts.append(f"blur {self.blur_px} px")
        return ", ".join(parts) or "clean"


@dataclass(frozen=True)
class MethodConfig:
    """What differs between the compared methods, and what they share (inflation, controller, map sizes).

    Attributes:
        inflation_radius: [m] Nav2 inflation for every costmap method (the paper's 0.8 m).
        cost_scaling_factor: [1/m] Nav2's exponential decay.
        map_size: [m] side of the robot-centred LiDAR ESDF and fused windows.
        resolution: [m] costmap cell (the paper's 5 cm).
        sample_fraction: Gaussian samples for "ours" (0 = means only); set per method by ``make_method``.
        front_depth: [m] depth of the front region F (GSplat ESDF), [0.25, 10].
        front_width: [m] its width (the paper's 8 m).
        front_rear: [m] F behind base_link, in the mapper and the fusion alike, [0, 5]: half the robot's
            length plus a margin keeps the GSplat decision under the footprint (the LiDAR sees the
            foliage the robot is pushing through as lethal).
        gsplat_fill_unknown: [m] cells of F the camera never saw (vegetation interiors) within this of
            an observed cell take its cost (``TraversabilityConfig.fill_unknown``), [0, 5].
        gsplat_lethal_min_size: [m] lethal specks of the GSplat grid narrower than this are dropped
            (``TraversabilityConfig.lethal_min_size``), [0, 1].
        gsplat_lethal_min_height: [m] lethal points at most this high above the ground count only next
            to a higher lethal point (``TraversabilityConfig.lethal_min_height``; the colour segmenter
            calls dark stones on gravel and shadows on mulch obstacle), [0, 1].
        cost_opening_px: [px] grey-scale opening of the cost image before painting
            (``MapperConfig.cost_opening_px``; removes the colour segmenter's isolated obstacle
            pixels on gravel), [0, 15].
        gsplat_iterations: optimisation iterations per GSplat update (fixed, so trials are deterministic;
            one keyframe per iteration).
        gsplat_d_max: [m] the cost-volume ESDF's d_max in ``d = (1 - c) d_max``: 3.2 m puts the
            segmentation's high-resistance vegetation (cost 0.75) at 0.8 m, the edge of the inflation,
            so it stays traversable (what the mapper's own d_max = 2 m does for its assumed cost 0.6).
        mppi_batch_size: MPPI rollouts per cycle.
        plan_through_unknown: the guide planner may cross unknown cells (Nav2's allow_unknown).
        mppi_unknown_cost: the MPPI cost critic's cost [0, 254] of an unknown cell (its default 200).
        segmentation: segmentation backend for "ours" ("color": weight-free; "clipseg" needs weights).
        corruption: segmentation corruption (robustness table).
    """

    inflation_radius: float = 0.8
    cost_scaling_factor: float = 3.0
    map_size: float = 20.0
    resolution: float = 0.05
    sample_fraction: float = 1.0
    front_depth: float = 4.0
    front_width: float = 8.0
    front_rear: float = 1.0
    gsplat_fill_unknown: float = 1.0
    gsplat_lethal_min_size: float = 0.15
    gsplat_lethal_min_height: float = 0.1
    cost_opening_px: int = 3
    gsplat_iterations: int = 0
    gsplat_d_max: float = 3.2
    mppi_batch_size: int = 2000
    plan_through_unknown: bool = True
    mppi_unknown_cost: int = 200
    segmentation: str = "color"
    corruption: CorruptionConfig = field(default_factory=CorruptionConfig)

    def __post_init__(self) -> None:
        check_range("inflation_radius", self.inflation_radius, 0.0, 5.0, unit="m")
        check_range("cost_scaling_factor", self.cost_scaling_factor, 0.0, 100.0, unit="1/m")
        check_range("map_size", self.map_size, 5.0, 200.0, unit="m")
        check_range("resolution", self.resolution, 0.01, 0.5, unit="m")
        check_range("sample_fraction", self.sample_fraction, 0.0, 1.0)
        check_range("front_depth", self.front_depth, 0.25, 10.0, unit="m")
        check_range("front_width", self.front_width, 1.0, 20.0, unit="m")
        check_range("front_rear", self.front_rear, 0.0, 5.0, unit="m")
        check_range("gsplat_fill_unknown", self.gsplat_fill_unknown, 0.0, 5.0, unit="m")
        check_range("gsplat_lethal_min_size", self.gsplat_lethal_min_size, 0.0, 1.0, unit="m")
        check_range("gsplat_lethal_min_height", self.gsplat_lethal_min_height, 0.0, 1.0, unit="m")
        check_range("cost_opening_px", self.cost_opening_px, 0, 15, unit="px")
        check_range("gsplat_iterations", self.gsplat_iterations, 0, 50)
        check_range("gsplat_d_max", self.gsplat_d_max, 0.1, 1000.0, unit="m")
        check_range("mppi_batch_size", self.mppi_batch_size, 16, 100000)
        check_range("mppi_unknown_cost", self.mppi_unknown_cost, 0, 254)
        if self.segmentation not in ("color", "clipseg"):
            raise ValueError(f"segmentation must be one of ('color', 'clipseg'), got {self.segmentation!r}")


@dataclass(frozen=True)
class BenchConfig:
    """One benchmark run: robot, timing, trial rules and the shared method settings."""

    robot: str = "ghost"
    timing: TimingConfig = field(default_factory=TimingConfig)
    trial: TrialConfig = field(default_factory=TrialConfig)
    method: MethodConfig = field(default_factory=MethodConfig)
