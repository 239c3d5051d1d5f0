"""The ROS-free MPPI follower: costmap + goal(s) + robot state in, velocity command out.

Used by the ``mppi_follower`` node and by closed-loop simulations and benchmarks alike::

    ctrl = MppiController(MppiConfig(), load_robot("jackal"))
    ctrl.set_costmap(costmap_grid, stamp_ns)          # Grid2D of uint8 Nav2 costs, odom frame
    ctrl.set_goal(Goal(10.0, 2.0))                    # or ctrl.set_waypoints([...])
    cmd, info = ctrl.compute(RobotState(x, y, yaw, vx, vy, wz, stamp_ns), now_ns)
    ctrl.state                                        # idle | following | recovering | reached | failed
    ctrl.global_costmap                               # the rolling global costmap the guide path is planned on

The guide path is planned on a rolling global costmap (``core.mppi.global_costmap``) fed with
every costmap (``global_costmap.enabled``; off: on the latest costmap alone), and it is kept
until a new route to the same goal is clearly cheaper (``planner.switch_ratio``) or the current
one is blocked (``route_switch`` events say which).

Frames: costmap, goals and the robot pose share one fixed frame (``odom``); velocities and commands
are in base_link. Time: int nanoseconds.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from splatblox_ros.core.costmap import INSCRIBED, UNKNOWN
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi.config import MppiConfig
from splatblox_ros.core.mppi.costmap_view import CostmapView
from splatblox_ros.core.mppi.critics import make_critics
from splatblox_ros.core.mppi.critics.base import wrap_angle
from splatblox_ros.core.mppi.freeze import FreezeDetector, Recovery
from splatblox_ros.core.mppi.global_costmap import GlobalCostmap
from splatblox_ros.core.mppi.goals import Goal, GoalRejected, Mission
from splatblox_ros.core.mppi.models import make_motion_model
from splatblox_ros.core.mppi.optimizer import Optimizer, OptimizerResult
from splatblox_ros.core.mppi.path import PathView, path_length
from splatblox_ros.core.mppi.planner import CostToGo, GuidePlanner, PlanResult, path_cost
from splatblox_ros.core.robot import RobotConfig, RobotState
from splatblox_ros.core.units import NS


class FollowerState(StrEnum):
    IDLE = "idle"
    FOLLOWING = "following"
    RECOVERING = "recovering"
    REACHED = "reached"
    FAILED = "failed"


@dataclass
class Event:
    stamp_ns: int
    kind: str  # goal, waypoint_reached, reached, freeze, recovery_done, failed, rejected, safety_stop,
    # route_switch, global_costmap_reset
    detail: str = ""


@dataclass
class ControlInfo:
    """What happened in one ``compute`` call (for diagnostics and visualisation).

    Attributes:
        state: follower state after the call.
        reason: why the command is what it is (e.g. "costmap stale (1.3 s > 1.0 s)").
        cmd: [3] the command (vx, vy, wz).
        plan: [P, 2] guide path or None.
        optimal_path: [T, 3] (x, y, yaw) of the optimal sequence, or None.
        result: this cycle's optimizer output (its rollouts, costs, weights), or None when MPPI
            did not run (stopped, at the goal, recovering).
        loop_ms: [ms] time of the call; optimizer_ms: of the MPPI cycle.
        costmap_age_s, odom_age_s: [s].
        dist_to_goal: [m] to the current target; remaining: [m] along the plan to the final goal.
        footprint_cleared: cells under the footprint this cycle's MPPI treated as free (the robot
            stood in collision by the costmap: ``CostmapView.cleared_under``), 0 normally.
        waypoint_index: current waypoint; recoveries: tried for it; freeze_reason: last freeze.
    """

    state: FollowerState
    reason: str = ""
    cmd: np.ndarray = field(default_factory=lambda: np.zeros(3))
    plan: np.ndarray | None = None
    optimal_path: np.ndarray | None = None
    result: OptimizerResult | None = None
    loop_ms: float = 0.0
    optimizer_ms: float = 0.0
    costmap_age_s: float = math.nan
    odom_age_s: float = math.nan
    dist_to_goal: float = math.nan
    remaining: float = math.nan
    waypoint_index: int = 0
    recoveries: int = 0
    freeze_reason: str = ""
    footprint_cleared: int = 0


class MppiController:
    """Nav2-style MPPI path follower on a costmap, with a guide path, waypoints, freeze detection
    and recovery. Not thread-safe: call from one thread (the node's executor)."""

    def __init__(self, cfg: MppiConfig, robot: RobotConfig) -> None:
        self.cfg = cfg
        self.robot = robot
        self.model = make_motion_model(cfg.motion_model or robot.motion_model, robot.limits)
        self.critics = make_critics(cfg, robot)
        self.optimizer = Optimizer(cfg, self.model, self.critics)
        gcfg = cfg.global_costmap
        self.global_map: GlobalCostmap | None = GlobalCostmap(gcfg) if gcfg.enabled else None
        if self.global_map is None:
            self.planner = GuidePlanner(cfg.planner)
            self.coarse_planner: GuidePlanner | None = None
        else:  # the local window of the global map (already at the planning resolution) + the rest, coarse
            self.planner = GuidePlanner(replace(cfg.planner, downsample=1))
            self.coarse_planner = GuidePlanner(replace(cfg.planner, downsample=gcfg.coarse_factor))
        self._planned_version = -1  # the global map's version the planners last saw
        self._ctg: CostToGo | None = None
        self._ctg_goal: tuple | None = None  # (goal x, goal y, map moves, map resets) of the coarse search
        self._ctg_at: tuple[float, float] | None = None  # local window centre at the coarse search
        self._near: np.ndarray | None = None
        self.route_switches = 0
        self.freeze = FreezeDetector(cfg.freeze)
        self.recovery = Recovery(cfg.freeze, robot.limits.wz_max)
        self.state = FollowerState.IDLE
        self.events: list[Event] = []
        self._costmap_grid: Grid2D | None = None
        self._view: CostmapView | None = None
        self._view_stale = False
        self.costmap_stamp_ns: int | None = None
        self.mission: Mission | None = None
        self.plan: PlanResult | None = None
        self.path: PathView | None = None
        self.last_result: OptimizerResult | None = None
        self._plan_stamp_ns: int | None = None
        self._plan_due = True
        self._last_compute_ns: int | None = None
        self._recoveries = 0
        self._freeze_reason = ""
        self._xy_reached = False
        self._stop_reason = ""

    # ------------------------------------------------------------------------------- inputs
    def set_costmap(self, costmap: Grid2D, stamp_ns: int) -> None:
        """A new costmap: Grid2D of uint8 Nav2 costs in the odom frame, stamped ``stamp_ns``."""
        if costmap.data.dtype != np.uint8 or costmap.data.ndim != 2:
            raise ValueError(f"costmap must be a 2D grid of uint8 Nav2 costs, got {costmap.data.dtype} {costmap.data.shape}")
        self._costmap_grid = costmap
        self._view_stale = True  # the lookups are rebuilt lazily (now, when the planner needs them)
        self._near = self._near_collision()
        if self.global_map is None:
            self.planner.set_costmap(costmap, self._near)
        else:
            final = None if self.mission is None else (self.mission.goals[-1].x, self.mission.goals[-1].y)
            st = self.global_map.update(costmap, stamp_ns, self._near, final)
            if st.reset:  # time went backwards (bag loop, simulator reset): the old map and route are void
                self.events.append(Event(int(stamp_ns), "global_costmap_reset", "costmap stamp went back in time"))
                self.plan = self.path = None
                self._plan_due = True
                self._ctg_at = None
        self.costmap_stamp_ns = int(stamp_ns)

    @property
    def global_costmap(self) -> Grid2D | None:
        """The rolling global costmap (uint8 Nav2 costs, 255 unknown; odom frame), or None when
        disabled or before the first costmap."""
        return None if self.global_map is None else self.global_map.grid

    def refresh_costmap(self, stamp_ns: int) -> None:
        """The current costmap is still valid at ``stamp_ns`` (a static map in simulation)."""
        if self._costmap_grid is not None:
            self.costmap_stamp_ns = int(stamp_ns)

    def _near_collision(self) -> np.ndarray | None:
        """[rows, cols] bool: cells where every footprint orientation touches the cost critic's
        near-collision cost (None without footprint checks or a planner penalty for them)."""
        c = self.cfg.cost
        if not (c.consider_footprint and self.cfg.planner.near_collision_penalty > 0):
            return None
        return self.costmap.lowest_footprint_cost() >= c.near_collision_cost  # the view the cycle uses

    @property
    def costmap(self) -> CostmapView | None:
        """Lookups of the latest costmap (built on first use after an update)."""
        if self._view_stale and self._costmap_grid is not None:
            c = self.cfg.cost
            self._view = CostmapView(self._costmap_grid, self.robot.footprint_polygon(), c.unknown_cost,
                                     c.footprint_yaw_bins if c.consider_footprint else 0)
            self._view_stale = False
        return self._view

    def check_goal(self, goal: Goal) -> None:
        """Raise GoalRejected for a goal in a lethal or inscribed cell of the current costmap."""
        g = self._costmap_grid
        if g is None:
            return
        r, c, inside = g.index_of(np.array([[goal.x, goal.y]]))
        if not inside[0]:
            return
        cost = int(g.data[r[0], c[0]])
        if cost != UNKNOWN and cost >= INSCRIBED:
            kind = "lethal" if cost > INSCRIBED else "inscribed (closer to an obstacle than the robot's inscribed radius)"
            raise GoalRejected(f"goal ({goal.x:.2f}, {goal.y:.2f}) rejected: its costmap cell is {kind}, cost {cost}")

    def set_goal(self, goal: Goal, stamp_ns: int = 0) -> None:
        """A single goal (preempts any current one). Raises GoalRejected."""
        self.set_waypoints([goal], stamp_ns)

    def set_waypoints(self, goals: list[Goal], stamp_ns: int = 0) -> None:
        """Waypoints followed in order, the last one the final goal (preempts). Raises GoalRejected
        (naming the waypoint) when one lies in a lethal or inscribed cell."""
        goals = [g if isinstance(g, Goal) else Goal(*g) for g in goals]
        if not goals:
            raise GoalRejected("empty waypoint list")
        for i, g in enumerate(goals):
            try:
                self.check_goal(g)
            except GoalRejected as exc:
                self.events.append(Event(stamp_ns, "rejected", str(exc)))
                raise GoalRejected(f"waypoint {i}: {exc}" if len(goals) > 1 else str(exc)) from None
        self.mission = Mission(goals)
        self.state = FollowerState.FOLLOWING
        self.optimizer.reset()
        self.plan = self.path = None
        self._plan_due = True
        self._recoveries = 0
        self._freeze_reason = ""
        self._xy_reached = False
        self.freeze = FreezeDetector(self.cfg.freeze)
        self.events.append(Event(stamp_ns, "goal", f"{len(goals)} goal(s), final ({goals[-1].x:.2f}, {goals[-1].y:.2f})"))

    def cancel(self, stamp_ns: int = 0) -> None:
        """Drop the mission: state idle, zero commands."""
        self.mission = None
        self.state = FollowerState.IDLE
        self.optimizer.reset()
        self.events.append(Event(stamp_ns, "cancel"))

    # ------------------------------------------------------------------------------ control
    def compute(self, state: RobotState, stamp_ns: int) -> tuple[np.ndarray, ControlInfo]:
        """The command (vx, vy, wz) [m/s, m/s, rad/s] for now and what led to it."""
        t0 = time.perf_counter()
        dt_s = self.cfg.model_dt if self._last_compute_ns is None else max((stamp_ns - self._last_compute_ns) / NS, 0.0)
        self._last_compute_ns = stamp_ns
        info = ControlInfo(self.state)
        if self.costmap_stamp_ns is not None:
            info.costmap_age_s = (stamp_ns - self.costmap_stamp_ns) / NS
        info.odom_age_s = 0.0 if state.stamp_ns is None else (stamp_ns - state.stamp_ns) / NS
        cmd = self._compute(state, stamp_ns, dt_s, info)
        info.cmd = cmd
        info.state = self.state
        info.plan = None if self.plan is None else self.plan.path
        info.recoveries = self._recoveries
        info.freeze_reason = self._freeze_reason
        info.loop_ms = (time.perf_counter() - t0) * 1e3
        return cmd, info

    def _zero(self, info: ControlInfo, reason: str) -> np.ndarray:
        info.reason = reason
        return np.zeros(3)

    def _compute(self, state: RobotState, now: int, dt_s: float, info: ControlInfo) -> np.ndarray:
        """One cycle: inputs fresh, then the mission (waypoints passed, final goal reached), the
        guide path, freeze detection and recovery, and else the MPPI command."""
        if self.state in (FollowerState.IDLE, FollowerState.REACHED, FollowerState.FAILED):
            return self._zero(info, {"idle": "no goal", "reached": "goal reached", "failed": "mission failed"}[self.state.value])
        stale = self._stale_inputs(info)
        if stale:
            return self._safety_stop(now, state, info, stale)
        if self._stop_reason:  # inputs are fresh again: restart the freeze clock
            self._stop_reason = ""
            self.freeze.reset(now, (state.x, state.y), math.inf)
        pose = state.pose
        goal, d_goal = self._current_target(state, now, info)
        if self.mission.is_final and (self._xy_reached or d_goal < self.cfg.xy_goal_tolerance):
            return self._at_goal(state, now, dt_s, info, goal)
        if self._replan_due(now):
            self._replan(pose, goal, now)
        remaining = self._remaining(state)
        info.remaining = remaining
        cmd = self._check_freeze(state, pose, now, remaining, info)
        if cmd is None and self.state == FollowerState.RECOVERING:
            cmd = self._recover(state, pose, now, dt_s, info, goal, remaining)
        if cmd is not None:
            return cmd
        return self._mppi_command(state, pose, dt_s, info, goal, d_goal)

    def _stale_inputs(self, info: ControlInfo) -> str:
        """Why the inputs cannot be used now (no costmap yet, costmap or odometry too old), or ""."""
        if self._costmap_grid is None:
            return "no costmap received yet"
        if info.costmap_age_s > self.cfg.costmap_timeout_s:
            return f"costmap stale ({info.costmap_age_s:.2f} s > {self.cfg.costmap_timeout_s} s)"
        if info.costmap_age_s < -self.cfg.costmap_timeout_s:  # stamped after now: from before a clock jump
            return f"costmap stale (stamped {-info.costmap_age_s:.2f} s in the future: clock jump?)"
        if info.odom_age_s > self.cfg.odom_timeout_s:
            return f"odometry stale ({info.odom_age_s:.2f} s > {self.cfg.odom_timeout_s} s)"
        return ""

    def _current_target(self, state: RobotState, now: int, info: ControlInfo) -> tuple[Goal, float]:
        """The mission's current target and the distance [m] to it; an intermediate waypoint
        within ``waypoint_tolerance`` counts as visited first (new plan, fresh recoveries)."""
        mission = self.mission
        goal = mission.current
        d_goal = math.hypot(goal.x - state.x, goal.y - state.y)
        if not mission.is_final and d_goal < self.cfg.waypoint_tolerance:
            self.events.append(Event(now, "waypoint_reached", f"waypoint {mission.index}"))
            mission.advance()
            self._recoveries = 0
            self._plan_due = True
            self.freeze.reset(now, (state.x, state.y), math.inf)
            goal = mission.current
            d_goal = math.hypot(goal.x - state.x, goal.y - state.y)
        info.waypoint_index = mission.index
        info.dist_to_goal = d_goal
        return goal, d_goal

    def _replan_due(self, now: int) -> bool:
        """A new plan is asked for (goal, waypoint, recovery) or the last one is ``1 / replan_rate_hz`` old."""
        return (self._plan_due or self._plan_stamp_ns is None
                or (now - self._plan_stamp_ns) / NS >= 1.0 / self.cfg.planner.replan_rate_hz)

    def _check_freeze(self, state: RobotState, pose: np.ndarray, now: int, remaining: float,
                      info: ControlInfo) -> np.ndarray | None:
        """While following: a freeze starts a recovery (state recovering, None returned), or fails
        the mission with a zero command once this goal's ``max_recoveries`` are used up."""
        if self.state != FollowerState.FOLLOWING:
            return None
        why = self.freeze.update(now, (state.x, state.y), remaining)
        if not why:
            return None
        self._freeze_reason = why
        self.events.append(Event(now, "freeze", f"{why}: no progress for {self.cfg.freeze.freeze_time_s} s"))
        if self._recoveries >= self.cfg.freeze.max_recoveries:
            self.state = FollowerState.FAILED
            self.events.append(Event(now, "failed", f"frozen ({why}) after {self._recoveries} recoveries"))
            return self._zero(info, f"failed: frozen ({why}) after {self._recoveries} recoveries")
        self._recoveries += 1
        self.state = FollowerState.RECOVERING
        self.recovery.start(now, pose, self.costmap)
        return None

    def _recover(self, state: RobotState, pose: np.ndarray, now: int, dt_s: float, info: ControlInfo, goal: Goal,
                 remaining: float) -> np.ndarray | None:
        """While recovering: the recovery's (ramped) command; once it ends, back to following on a
        fresh plan and a reset solution (None: the MPPI command follows)."""
        cmd = self.recovery.step(now, pose, self._plan_heading(state), self.costmap, self.cfg.model_dt)
        if cmd is not None:
            info.reason = f"recovery {self._recoveries}/{self.cfg.freeze.max_recoveries}: {self.recovery.phase}"
            return self._ramp(cmd, state, dt_s)
        self.events.append(Event(now, "recovery_done", f"recovery {self._recoveries}"))
        self.state = FollowerState.FOLLOWING
        self.optimizer.reset()
        self.freeze.reset(now, (state.x, state.y), remaining)
        self._plan_due = True
        self._replan(pose, goal, now)
        return None

    def _mppi_command(self, state: RobotState, pose: np.ndarray, dt_s: float, info: ControlInfo, goal: Goal,
                      d_goal: float) -> np.ndarray:
        """One MPPI cycle toward ``goal`` (the solution shifted by the elapsed time first)."""
        self.optimizer.shift(int(round(dt_s / self.cfg.model_dt)))
        final = self.mission.is_final
        view, cleared = self.costmap.cleared_under(state.x, state.y, state.yaw)
        res = self.optimizer.optimize(pose, state.velocity, view, self.path, goal.as_tuple(), final,
                                      d_goal if final else math.inf, self.cfg.xy_goal_tolerance)
        self.last_result = res
        info.optimizer_ms = res.total_ms
        info.optimal_path = res.optimal_path(self.model, pose, self.cfg.model_dt)
        info.result = res
        info.footprint_cleared = cleared
        info.reason = "all rollouts collide" if res.all_collide else "following"
        if cleared:
            info.reason += f" ({cleared} lethal or inscribed cells under the footprint cleared)"
        return res.cmd.astype(np.float64)

    def _safety_stop(self, now: int, state: RobotState, info: ControlInfo, reason: str) -> np.ndarray:
        if reason != self._stop_reason:
            self.events.append(Event(now, "safety_stop", reason))
        self._stop_reason = reason
        self.optimizer.reset()
        return self._zero(info, reason)

    def _at_goal(self, state: RobotState, now: int, dt_s: float, info: ControlInfo, goal: Goal) -> np.ndarray:
        """Inside the xy tolerance (latched, as Nav2's stateful goal checker): rotate to the goal
        heading in place, then report reached."""
        self._xy_reached = True
        err = 0.0 if not goal.has_yaw else float(wrap_angle(np.float32(goal.yaw - state.yaw)))
        if abs(err) <= self.cfg.yaw_goal_tolerance:
            self.state = FollowerState.REACHED
            self.mission.advance()
            self.events.append(Event(now, "reached", f"goal ({goal.x:.2f}, {goal.y:.2f})"))
            return self._zero(info, "goal reached")
        wz_max = self.robot.limits.wz_max
        wz = math.copysign(min(max(2.0 * abs(err), 0.2), wz_max), err)
        info.reason = f"rotating to the goal heading ({err:+.2f} rad)"
        return self._ramp(np.array([0.0, 0.0, wz]), state, dt_s)

    def _ramp(self, cmd: np.ndarray, state: RobotState, dt_s: float) -> np.ndarray:
        """Limit the change from the current velocity to the acceleration limits over ``dt_s``."""
        dt = max(dt_s, self.cfg.model_dt)
        step = self.model.a_max * dt
        v0 = state.velocity
        out = np.clip(cmd, v0 - step, v0 + step)
        return self.model.clip_velocity(out.astype(np.float32)).astype(np.float64)

    def _replan(self, pose: np.ndarray, goal: Goal, now: int) -> None:
        """Plan; a periodic replan keeps the current route (hysteresis) unless the new one is
        clearly cheaper or the current one is blocked. A new goal, waypoint or recovery replaces it."""
        new = self.plan_route(pose[:2], (goal.x, goal.y))
        cur, ratio = self.plan, self.cfg.planner.switch_ratio
        keep = None
        if not self._plan_due and cur is not None and cur.reaches_goal and new.reaches_goal and ratio < 1.0:
            rest = self._rest_of_route(pose)
            c_cur, blocked = self._route_cost(rest)
            c_new, _ = self._route_cost(new.path)
            if blocked:
                self.route_switches += 1
                self.events.append(Event(now, "route_switch", f"current route blocked (new route cost {c_new:.1f})"))
            elif c_new < ratio * c_cur:
                self.route_switches += 1
                self.events.append(Event(now, "route_switch", f"cheaper: {c_new:.1f} < {ratio} x {c_cur:.1f}"))
            else:
                keep = rest
        if keep is not None:
            self.plan = PlanResult(keep, True, path_length(keep), "", new.planning_ms)
        else:
            self.plan = new
        self.path = PathView(self.plan.path, self.costmap.resolution, self.planner.grid)
        self._plan_stamp_ns = now
        self._plan_due = False

    def plan_route(self, start_xy, goal_xy, full: bool = False) -> PlanResult:
        """A fresh guide path from ``start_xy`` to ``goal_xy`` [m, odom] (no hysteresis): on the
        latest costmap, or on the global costmap (the local costmap's extent at the planning
        resolution, the rest through the coarse cost to go).

        The coarse backward search is reused while the goal is the same, the map has not moved
        and the local window moved less than ``global_costmap.coarse_replan_distance``: every
        costmap since then was written inside (nearly) the current window, which the fine search
        sees exactly. ``full``: search anew regardless."""
        goal = Goal(float(goal_xy[0]), float(goal_xy[1]))
        if self._costmap_grid is None:
            raise RuntimeError("plan_route called before the first costmap")
        if self.global_map is None:
            return self.planner.plan(start_xy, (goal.x, goal.y))
        t0 = time.perf_counter()
        gm = self.global_map
        lg = self._costmap_grid
        h = 0.5 * lg.resolution
        bounds = (lg.origin[0] - h, lg.origin[0] + (lg.cols - 0.5) * lg.resolution,
                  lg.origin[1] - h, lg.origin[1] + (lg.rows - 0.5) * lg.resolution)
        if self._planned_version != gm.version:  # a new costmap was written since the last plan
            window, near = gm.crop(bounds)
            self.planner.set_costmap(window, near)
            self._planned_version = gm.version
        centre = (0.5 * (bounds[0] + bounds[1]), 0.5 * (bounds[2] + bounds[3]))
        key = (goal.x, goal.y, gm.moves, gm.resets)
        moved = math.inf if self._ctg_at is None else math.hypot(centre[0] - self._ctg_at[0], centre[1] - self._ctg_at[1])
        if full or self._ctg_goal != key or moved >= self.cfg.global_costmap.coarse_replan_distance:
            self.coarse_planner.set_costmap(gm.grid, gm.near)
            self._ctg = self.coarse_planner.cost_to_go((goal.x, goal.y))
            self._ctg_goal, self._ctg_at = key, centre
        plan = self.planner.plan(start_xy, (goal.x, goal.y), self._ctg)
        plan.planning_ms = (time.perf_counter() - t0) * 1e3
        return plan

    def _rest_of_route(self, pose: np.ndarray) -> np.ndarray:
        """[K, 2] the current guide path from the robot on (the robot, then the path beyond the
        path point nearest to it)."""
        pts = self.path.points.astype(np.float64)
        i = int(self.path.nearest_index(np.float32(pose[0]), np.float32(pose[1])))
        return np.vstack([pose[None, :2], pts[min(i + 1, len(pts) - 1) :]])

    def _route_cost(self, path_xy: np.ndarray) -> tuple[float, bool]:
        """(cost, blocked) of a path on the map the planner uses (``planner.path_cost``)."""
        if self.global_map is None:
            return path_cost(path_xy, self._costmap_grid, self._near, self.cfg.planner)
        return path_cost(path_xy, self.global_map.grid, self.global_map.near, self.cfg.planner)

    def _remaining(self, state: RobotState) -> float:
        """[m] distance left to the current target along the guide path (plus the straight part
        beyond the path's end when the plan stops short)."""
        if self.path is None or len(self.path) == 0:
            return math.inf
        i = int(self.path.nearest_index(np.float32(state.x), np.float32(state.y)))
        px, py = self.path.points[i]
        tail = self.plan.remaining - self.path.length if self.plan is not None else 0.0
        return float(self.path.length - self.path.arc[i] + math.hypot(px - state.x, py - state.y) + max(tail, 0.0))

    def _plan_heading(self, state: RobotState) -> float | None:
        """Heading [rad] from the robot to the guide path ~1 m ahead, or None without a plan."""
        if self.path is None or len(self.path) < 2:
            return None
        i = int(self.path.nearest_index(np.float32(state.x), np.float32(state.y)))
        j = min(i + int(round(1.0 / self.path.spacing)), len(self.path) - 1)
        tx, ty = self.path.points[j]
        if math.hypot(tx - state.x, ty - state.y) < 1e-3:
            return None
        return math.atan2(ty - state.y, tx - state.x)
