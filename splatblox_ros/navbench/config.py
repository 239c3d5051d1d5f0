"""Configuration of the closed-loop navigation benchmark (issues #9, #18): one frozen dataclass per concern.

The methods run the **shipped configuration**: the mapper, fusion, follower, LiDAR ESDF and
segmentation settings are read from the nodes' params files (config/*.yaml, ``navbench.shipped``),
not set here. What is here is what a scenario dictates (robot preset, sensor rates and
resolutions, odometry error), how a trial is judged, and the ablation knobs (sample fraction, front
depth, optimisation off, segmentation corruption), each off / at the shipped value by default.

Units: metres, seconds, hertz. Every field is validated in ``__post_init__`` (a ``ValueError``
naming the field and its allowed range). The defaults are what ``splatblox-navbench`` runs and
what docs/benchmark.md reports; change them only through the CLI flags so a report always states
what produced it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from splatblox_ros.core.checks import check_range
from splatblox_ros.sim.odometry import OdometryConfig

METHODS = ("dwa", "lidar_esdf", "ours_means", "ours_all")
SHORT_RANGE = ("S1", "S2", "S3", "S4")
LONG_RANGE = ("L1", "L2")
#: scenarios outside the paper's tables: T1, thin rigid structures (stakes, a wire fence) among grass
EXTRA_SCENARIOS = ("T1",)

#: Seeds, fixed in advance (docs/navbench.md "Seeds"). Settings are tuned on the development range
#: only; tables, ablations and robustness report the test range, which nobody tunes on.
DEV_SEEDS = tuple(range(0, 10))
TEST_SEEDS = tuple(range(1000, 1020))  # 20 trials per short-range / ablation cell
TEST_SEEDS_LONG = tuple(range(1000, 1005))  # 5 trials per long-range cell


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
        lidar_columns: OS1 columns per scan (512, 1024 or 2048: real OS1-32 modes); 0 = the robot
            preset's (1024 for both presets). Fewer only behind ``--reduced-sensors`` (reported).
        camera_width, camera_height: [px] rendered camera resolution (segmented at this size); 0 = the
            robot preset's (640 x 480). Smaller only behind ``--reduced-sensors`` (reported). The GSplat
            keyframe render size is the shipped ``gsplat.render_width/height``.
        lidar_esdf_latency_s: [s] LiDAR ESDF update (integrate + EDT + costmap).
        gsplat_latency_s: [s] segmentation + GSplat mapper update; 1 / 2.09 Hz = the paper's rate.
        fusion_latency_s: [s] ESDF fusion + costmap.
        dwa_latency_s: [s] scan -> DWA command.
        measured_latency: use each stage's measured wall time instead of the fixed latencies.
    """

    control_rate_hz: float = 20.0
    lidar_rate_hz: float = 10.0
    camera_rate_hz: float = 10.0
    lidar_columns: int = 0
    camera_width: int = 0
    camera_height: int = 0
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
        if self.lidar_columns not in (0, 512, 1024, 2048):
            raise ValueError(f"lidar_columns must be 0 (the preset's), 512, 1024 or 2048, got {self.lidar_columns}")
        if (self.camera_width == 0) != (self.camera_height == 0):
            raise ValueError(f"camera_width and camera_height must both be 0 (the preset's) or both set, got "
                             f"{self.camera_width} x {self.camera_height}")
        if self.camera_width:
            check_range("camera_width", self.camera_width, 16, 1920, unit="px")
            check_range("camera_height", self.camera_height, 12, 1440, unit="px")
        for name in ("lidar_esdf_latency_s", "gsplat_latency_s", "fusion_latency_s", "dwa_latency_s"):
            check_range(name, getattr(self, name), 0.0, 10.0, unit="s")

    @property
    def reduced_sensors(self) -> bool:
        """True when a sensor runs below the robot preset's resolution (reports say so)."""
        return self.lidar_columns != 0 or self.camera_width != 0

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
        blob_count: persistent wrong-class blobs alive at any time (0 = off), [0, 50]; see
            ``corruption.PersistentBlobs``: spheres anchored in the world (they follow the scene).
        blob_radius: [m] mean blob radius (each drawn in 0.5-1.5 times it), (0, 5].
        blob_min_life_s, blob_max_life_s: [s] each blob is shown for a uniform time in this range.
        blob_min_range, blob_max_range: [m] ground distance from the camera at which blobs are anchored.
    """

    flip_fraction: float = 0.0
    blur_px: int = 0
    seed: int = 0
    blob_count: int = 0
    blob_radius: float = 0.5
    blob_min_life_s: float = 0.5
    blob_max_life_s: float = 2.0
    blob_min_range: float = 3.0
    blob_max_range: float = 10.0

    def __post_init__(self) -> None:
        check_range("flip_fraction", self.flip_fraction, 0.0, 1.0)
        check_range("blur_px", self.blur_px, 0, 50, unit="px")
        check_range("blob_count", self.blob_count, 0, 50)
        check_range("blob_radius", self.blob_radius, 0.0, 5.0, lo_open=True, unit="m")
        check_range("blob_min_life_s", self.blob_min_life_s, 0.0, 60.0, lo_open=True, unit="s")
        check_range("blob_max_life_s", self.blob_max_life_s, self.blob_min_life_s, 60.0, unit="s")
        check_range("blob_min_range", self.blob_min_range, 0.0, 100.0, unit="m")
        check_range("blob_max_range", self.blob_max_range, self.blob_min_range, 100.0, lo_open=True, unit="m")

    @property
    def active(self) -> bool:
        return self.flip_fraction > 0 or self.blur_px > 0 or self.blob_count > 0

    def label(self) -> str:
        parts = []
        if self.flip_fraction > 0:
            parts.append(f"flip {100 * self.flip_fraction:.0f}%")
        if self.blur_px > 0:
            parts.append(f"blur {self.blur_px} px")
        if self.blob_count > 0:
            parts.append(f"blobs {self.blob_count} x {self.blob_radius:g} m")
        return ", ".join(parts) or "clean"


GSPLAT_BUDGETS = ("shipped", "iterations")


@dataclass(frozen=True)
class MethodConfig:
    """What the benchmark varies on top of the shipped configuration (``navbench.shipped``).

    Attributes:
        sample_fraction: Gaussian samples for "ours" (0 = means only); set per method by ``make_method``
            (ours_means 0, ours_all the shipped ``mapper.sample_fraction``); the fraction ablation sets it.
        front_depth: [m] depth of the front region F in the mapper and the fusion alike; 0 = the shipped
            robot preset's ``front_region.depth``; the depth ablation sets it, [0.25, 10].
        optimisation: the GSplat keyframe optimisation at the shipped settings (``gsplat.max_iterations``,
            ``keyframes_per_iteration``); False = the "optimisation off" ablation (0 iterations).
        gsplat_budget: how the shipped wall-clock budget ``gsplat.update_budget_s`` applies:
            "shipped" (default): as the node applies it, on this machine (at most ``max_iterations``
            within the budget; the trial is then not bit-for-bit deterministic, and each record says
            how many iterations an update ran); "iterations": every update runs the shipped
            ``max_iterations`` whatever they cost (deterministic; about 4x the CPU time of a trial here).
        config_dir: folder of the nodes' params files ("" = the package's config/).
        corruption: segmentation corruption (robustness table).
    """

    sample_fraction: float = 1.0
    front_depth: float = 0.0
    optimisation: bool = True
    gsplat_budget: str = "shipped"
    config_dir: str = ""
    corruption: CorruptionConfig = field(default_factory=CorruptionConfig)

    def __post_init__(self) -> None:
        check_range("sample_fraction", self.sample_fraction, 0.0, 1.0)
        if self.front_depth != 0:
            check_range("front_depth", self.front_depth, 0.25, 10.0, unit="m")
        if self.gsplat_budget not in GSPLAT_BUDGETS:
            raise ValueError(f"gsplat_budget must be one of {GSPLAT_BUDGETS}, got {self.gsplat_budget!r}")


#: the benchmark's odometry error (LIO-SAM-like, docs/navbench.md "Odometry"): of the order of
#: 0.5-1 % of the distance travelled, mostly a per-trial scale and heading bias, plus a random walk
#: and per-pose noise. ``--exact-odometry`` turns it off.
BENCH_ODOMETRY = OdometryConfig(drift_xy=0.003, drift_yaw=0.0005, noise_xy=0.01, noise_yaw=0.002,
                                scale_std=0.005, yaw_bias_std=0.0002)


@dataclass(frozen=True)
class BenchConfig:
    """One benchmark run: robot, timing, trial rules, odometry error and the ablation knobs.

    Attributes:
        odometry: the odometry error model in the loop (``sim.odometry``; ``BENCH_ODOMETRY`` by default).
    """

    robot: str = "ghost"
    timing: TimingConfig = field(default_factory=TimingConfig)
    trial: TrialConfig = field(default_factory=TrialConfig)
    method: MethodConfig = field(default_factory=MethodConfig)
    odometry: OdometryConfig = field(default_factory=lambda: BENCH_ODOMETRY)
