"""Configuration of the MPPI follower: optimizer, critics, guide-path planner, goals, freeze/recovery.

Names and defaults follow Nav2's MPPI controller (``nav2_mppi_controller``) where a parameter
exists there (``batch_size``, ``time_steps``, ``model_dt``, ``temperature``, ``gamma``, ``vx_std``,
each critic's ``cost_weight`` / ``cost_power`` / ``threshold_to_consider``...), so a Nav2 user
finds them where expected. Velocity and acceleration limits come from the robot preset
(``config/robots/<robot>.yaml``), not from here. Every field maps 1:1 to a ROS parameter of the
``mppi_follower`` node (nested sections become ``<section>.<field>``).

Each critic's section is its own config class, defined next to the critic in
``core/mppi/critics/<name>.py`` and registered with it (``@register_critic``); ``MppiConfig``
gets one field per registered critic from that registry.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass

from splatblox_ros.core.checks import check_range
from splatblox_ros.core.mppi.critics import CRITICS

#: Every critic of the package, in registration order (critic modules by file name).
ALL_CRITICS = tuple(CRITICS)


# ------------------------------------------------------------------------------ planner / goals


@dataclass(frozen=True)
class PlannerConfig:
    """Cost-aware guide path on the costmap (Dijkstra = A* with a zero heuristic, compiled in scipy).

    Attributes:
        replan_rate_hz: [Hz] replanning rate while following (also replans on a new goal).
        downsample: plan on a grid ``downsample`` times coarser than the costmap (max-pooled
            costs, so lethal cells survive); 1 plans at full resolution.
        cost_penalty: [-] an edge costs ``length * (1 + cost_penalty * cost / 252)``.
        near_collision_penalty: [-] added to that factor in cells where every footprint orientation
            touches the cost critic's ``near_collision_cost`` (the critic charges ``critical_cost``
            there); 0 plans on the centre cost alone. Needs ``cost.consider_footprint``.
        allow_unknown: whether the path may cross unknown (255) cells.
        unknown_cost: cost [0, 252] of an unknown cell when ``allow_unknown``.
        any_angle: straighten the grid path by line of sight (Theta*-like, cost-aware).
        smoothing_window: [m] moving-average window applied to the path (0 = none).
        start_escape_radius: [m] non-lethal cells this close to the robot are passable, so a robot
            inside an inscribed band can still plan out of it.
        switch_ratio: [-] guide-path hysteresis: a newly planned route to the same goal replaces
            the current one only when its cost (re-costed on the latest map, as the planner's edge
            costs) is below ``switch_ratio`` times the current route's remaining cost, or when the
            current route is blocked (crosses an inscribed, lethal or forbidden unknown cell). 1.0
            takes every new plan (no hysteresis). Applies to plans that reach the goal.
        block_horizon: [m] only a blocking cell within this distance along the current route blocks
            it; farther ahead the comparison costs a blocking cell as an unknown one and charges no
            near-collision penalty (0: the whole route counts).
            The map far ahead is not decided yet: the GSplat side judges only the front region F
            (4 m deep), so beyond it the LiDAR's view of pliable vegetation closes a corridor that
            opens as the robot drives on; re-deciding on those cells made a diff-drive robot turn
            back and forth between two routes (docs/navbench.md, the Jackal in S4). New plans still
            avoid every blocking cell.
    """

    replan_rate_hz: float = 2.0
    downsample: int = 2
    cost_penalty: float = 3.0
    near_collision_penalty: float = 10.0
    allow_unknown: bool = True
    unknown_cost: int = 150
    any_angle: bool = True
    smoothing_window: float = 0.0
    start_escape_radius: float = 0.3
    switch_ratio: float = 0.8
    block_horizon: float = 3.0

    def __post_init__(self) -> None:
        check_range("replan_rate_hz", self.replan_rate_hz, 0.0, 100.0, lo_open=True)
        check_range("downsample", self.downsample, 1, 16)
        check_range("cost_penalty", self.cost_penalty, 0.0)
        check_range("near_collision_penalty", self.near_collision_penalty, 0.0, 1000.0)
        check_range("unknown_cost", self.unknown_cost, 0, 252)
        check_range("smoothing_window", self.smoothing_window, 0.0, 10.0)
        check_range("start_escape_radius", self.start_escape_radius, 0.0, 5.0)
        check_range("switch_ratio", self.switch_ratio, 0.0, 1.0, lo_open=True)
        check_range("block_horizon", self.block_horizon, 0.0, 1000.0, unit="m")


@dataclass(frozen=True)
class GlobalCostmapConfig:
    """The rolling global costmap the guide path is planned on (Nav2's global costmap).

    Each incoming local costmap is written where it observed the world (known cells overwrite,
    unknown cells leave the map as it was); the map moves (by whole cells, keeping the overlap)
    when the robot's window or the mission's final goal would leave it. The guide planner searches
    the local costmap's extent of it at ``resolution`` and the rest at ``coarse_resolution``.

    Attributes:
        enabled: plan on the global costmap (false: plan on the latest local costmap only).
        size: [m] side of the square map (120 m holds a 100 m mission with margins).
        resolution: [m] cell size (a whole multiple of the local costmap's keeps every lethal
            cell: cells are max-pooled; otherwise cells are sampled at their centres).
        coarse_resolution: [m] cell size of the far-route search beyond the local window, a whole
            multiple of ``resolution`` (costs max-pooled: a coarse cell is passable only where all
            its cells are).
        recentre_margin: [m] the local window and, where it fits, the final goal are kept this
            far inside the map's border.
        coarse_replan_distance: [m] the coarse search (cost to go beyond the local window) is
            reused until the local window has moved this far (or the goal or the map moved):
            what changed since lies inside the window, which the fine search sees exactly.
    """

    enabled: bool = True
    size: float = 120.0
    resolution: float = 0.1
    coarse_resolution: float = 0.5
    recentre_margin: float = 5.0
    coarse_replan_distance: float = 1.0

    def __post_init__(self) -> None:
        check_range("size", self.size, 10.0, 2000.0)
        check_range("resolution", self.resolution, 0.01, 1.0)
        check_range("coarse_resolution", self.coarse_resolution, 0.01, 10.0)
        k = self.coarse_resolution / self.resolution
        if abs(k - round(k)) > 1e-6 or round(k) < 1:
            raise ValueError(f"coarse_resolution must be a whole multiple of resolution={self.resolution} m, "
                             f"got {self.coarse_resolution}")
        check_range("recentre_margin", self.recentre_margin, 0.0, 0.25 * self.size)
        check_range("coarse_replan_distance", self.coarse_replan_distance, 0.0, 0.25 * self.size)

    @property
    def coarse_factor(self) -> int:
        """Cells per coarse cell side."""
        return int(round(self.coarse_resolution / self.resolution))


@dataclass(frozen=True)
class FreezeConfig:
    """Freeze detection (the paper: stuck, or oscillating for more than 10 s while not at the goal)
    and the recovery behaviour (back up, rotate toward the plan), tried a bounded number of times.

    Attributes:
        freeze_time_s: [s] no progress for this long is a freeze.
        min_progress: [m] the remaining distance to the goal (along the guide path) must shrink by
            this much within ``freeze_time_s``; otherwise the robot is frozen ("stuck" when it also
            stayed within ``stuck_radius`` of where it was, "oscillating" otherwise).
        stuck_radius: [m] see above.
        max_recoveries: recoveries tried per goal (waypoint) before the state becomes failed.
        backup_distance: [m] how far the recovery backs up (skipped when the footprint behind
            collides).
        backup_speed: [m/s] reverse speed while backing up.
        rotate_tolerance: [rad] the rotation ends when the heading is this close to the plan.
        recovery_timeout_s: [s] each recovery phase ends after this long at most.
    """

    freeze_time_s: float = 10.0
    min_progress: float = 0.5
    stuck_radius: float = 0.3
    max_recoveries: int = 3
    backup_distance: float = 0.4
    backup_speed: float = 0.2
    rotate_tolerance: float = 0.3
    recovery_timeout_s: float = 6.0

    def __post_init__(self) -> None:
        check_range("freeze_time_s", self.freeze_time_s, 0.0, lo_open=True)
        check_range("min_progress", self.min_progress, 0.0, lo_open=True)
        check_range("stuck_radius", self.stuck_radius, 0.0)
        check_range("max_recoveries", self.max_recoveries, 0, 100)
        check_range("backup_distance", self.backup_distance, 0.0, 5.0)
        check_range("backup_speed", self.backup_speed, 0.0, 5.0, lo_open=True)
        check_range("rotate_tolerance", self.rotate_tolerance, 0.0, 3.1416, lo_open=True)
        check_range("recovery_timeout_s", self.recovery_timeout_s, 0.0, lo_open=True)


# --------------------------------------------------------------------------------------- top level


def _with_critic_sections(cls):
    """Class decorator (applied before ``@dataclass``): one field per registered critic, named as the
    critic (its YAML section), of its config class with that class's defaults."""
    taken = set(cls.__annotations__)
    for name, critic in CRITICS.items():
        if name in taken:
            raise ValueError(f"critic '{name}' clashes with the MppiConfig field of that name")
        cls.__annotations__[name] = critic.config_class
        setattr(cls, name, field(default_factory=critic.config_class))
    return cls


@dataclass(frozen=True)
@_with_critic_sections
class MppiConfig:
    """The follower's whole configuration (one ROS parameter per field; sections nest). The node's
    own I/O knobs (control rate, message type, visualisation) are not here: they are the node's
    (``nodes/mppi_follower.py``, ``FollowerNodeConfig``); the controller takes time from its stamps.

    Attributes:
        robot: robot preset name or YAML path (footprint, limits, motion model).
        motion_model: "" = the preset's; else "diff_drive" or "omni".
        time_steps: rollout length [steps]; horizon = time_steps * model_dt.
        model_dt: [s] rollout step.
        batch_size: rollouts per iteration.
        iteration_count: optimizer iterations per control cycle.
        vx_std, vy_std, wz_std: [m/s, m/s, rad/s] sampling noise standard deviations.
        temperature: softmax temperature [-] (lower = greedier).
        gamma: [-] weight of the control cost term (Nav2's gamma).
        regenerate_noises: draw fresh noise every iteration (Nav2 default false: one noise set
            drawn at start, reused; the mean still moves every cycle).
        seed: noise generator seed.
        critics: active critics, names registered in ``core.mppi.critics.CRITICS``.
        xy_goal_tolerance: [m] final goal position tolerance.
        yaw_goal_tolerance: [rad] final goal heading tolerance (goals with a heading).
        waypoint_tolerance: [m] an intermediate waypoint counts as visited this close.
        costmap_timeout_s: [s] an older costmap gives a zero command.
        odom_timeout_s: [s] older odometry gives a zero command.
        <critic>: one section per registered critic (``constraint``, ``cost``, ``goal``...), its
            config class (``core/mppi/critics/<critic>.py``); added by ``_with_critic_sections``.
        planner, global_costmap, freeze: the guide path, its global costmap, freeze/recovery.
    """

    robot: str = "jackal"
    motion_model: str = ""
    time_steps: int = 56
    model_dt: float = 0.05
    batch_size: int = 2000
    iteration_count: int = 1
    vx_std: float = 0.2
    vy_std: float = 0.2
    wz_std: float = 0.4
    temperature: float = 0.3
    gamma: float = 0.015
    regenerate_noises: bool = False
    seed: int = 0
    critics: tuple[str, ...] = ("constraint", "cost", "goal", "goal_angle", "path_align", "path_follow",
                                "path_angle", "prefer_forward")
    xy_goal_tolerance: float = 0.25
    yaw_goal_tolerance: float = 0.25
    waypoint_tolerance: float = 0.5
    costmap_timeout_s: float = 1.0
    odom_timeout_s: float = 0.5
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    global_costmap: GlobalCostmapConfig = field(default_factory=GlobalCostmapConfig)
    freeze: FreezeConfig = field(default_factory=FreezeConfig)

    def __post_init__(self) -> None:
        if self.motion_model not in ("", "diff_drive", "omni"):
            raise ValueError(f"motion_model must be one of '', 'diff_drive', 'omni', got {self.motion_model!r}")
        check_range("time_steps", self.time_steps, 2, 1000)
        check_range("model_dt", self.model_dt, 0.0, 1.0, lo_open=True)
        check_range("batch_size", self.batch_size, 1, 100000)
        check_range("iteration_count", self.iteration_count, 1, 100)
        for name in ("vx_std", "vy_std", "wz_std"):
            check_range(name, getattr(self, name), 0.0, 10.0)
        check_range("temperature", self.temperature, 0.0, lo_open=True)
        check_range("gamma", self.gamma, 0.0)
        unknown = [c for c in self.critics if c not in CRITICS]
        if unknown:
            raise ValueError(f"critics must be a subset of {list(CRITICS)}, got unknown {unknown}")
        if len(set(self.critics)) != len(self.critics):
            raise ValueError(f"critics must not repeat a name, got {list(self.critics)}")
        check_range("xy_goal_tolerance", self.xy_goal_tolerance, 0.0, lo_open=True)
        check_range("yaw_goal_tolerance", self.yaw_goal_tolerance, 0.0, 3.1416, lo_open=True)
        check_range("waypoint_tolerance", self.waypoint_tolerance, 0.0, lo_open=True)
        check_range("costmap_timeout_s", self.costmap_timeout_s, 0.0, lo_open=True)
        check_range("odom_timeout_s", self.odom_timeout_s, 0.0, lo_open=True)

    def critic_config(self, name: str):
        """The config section of critic ``name``; a critic registered after this class was defined
        (a test, a plugin imported later) has no section: it gets its config class's defaults."""
        if name in _CRITIC_SECTIONS:
            return getattr(self, name)
        return CRITICS[name].config_class()


_CRITIC_SECTIONS = frozenset(f.name for f in fields(MppiConfig)) & frozenset(CRITICS)


def replace_nested(cfg, **changes):
    """``dataclasses.replace`` that also accepts ``section__field=value`` for nested sections."""
    from dataclasses import replace  # noqa: PLC0415 - local helper

    flat, nested = {}, {}
    for k, v in changes.items():
        if "__" in k:
            sec, sub = k.split("__", 1)
            nested.setdefault(sec, {})[sub] = v
        else:
            flat[k] = v
    for sec, sub in nested.items():
        cur = getattr(cfg, sec)
        if not is_dataclass(cur):
            raise ValueError(f"{sec} is not a config section")
        flat[sec] = replace_nested(cur, **sub)
    names = {f.name for f in fields(cfg)}
    bad = [k for k in flat if k not in names]
    if bad:
        raise ValueError(f"unknown config fields {bad} for {type(cfg).__name__}")
    return replace(cfg, **flat)
