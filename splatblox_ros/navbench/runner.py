"""The closed loop, ROS-free and in simulated time: world -> sensors -> method -> command -> world.

One control tick (``TimingConfig.control_rate_hz``) advances the simulator by one physics step;
LiDAR scans (with odometry) and camera frames fall due at their rates. Camera frames are rendered
lazily, only when a method's stage actually starts on them (frames dropped by a busy mapper cost
nothing). The trial ends when the robot reaches the final goal, touches a rigid object, freezes
(``FreezeMonitor``), the method gives up, or time runs out.

Odometry carries the benchmark's LIO-SAM-like error (``BenchConfig.odometry``): the method sees
only the estimate, the world and the judge use the truth. The goal is given in ``odom`` (which
coincides with the world at the start), so the robot reaches it as its odometry places it: a trial
is "reached" when the odometry pose is within ``goal_tolerance`` of the goal (on a real robot the
goal is where LIO-SAM says it is); collisions and freezes are judged on the true pose, and the
record keeps the true final distance to the goal and the odometry error at the end.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.mppi import RobotState
from splatblox_ros.core.robot import RobotConfig, load_robot
from splatblox_ros.core.transforms import invert, yaw_of
from splatblox_ros.core.units import NS
from splatblox_ros.navbench.config import BenchConfig
from splatblox_ros.navbench.methods import Method, make_method
from splatblox_ros.navbench.metrics import FreezeMonitor, TrialResult
from splatblox_ros.sim.lidar import LidarConfig
from splatblox_ros.sim.odometry import OdometryModel
from splatblox_ros.sim.scenarios import Scenario, make_scenario

START_NS = 100 * NS


def scan_points(scan: np.ndarray) -> np.ndarray:
    """[N, 3] float32 finite returns (lidar frame) of an organized OS1 scan (no-return = zeros)."""
    pts = np.stack([scan["x"], scan["y"], scan["z"]], axis=-1).reshape(-1, 3)
    keep = np.isfinite(pts).all(axis=1) & (np.abs(pts).sum(axis=1) > 0)
    return np.ascontiguousarray(pts[keep], dtype=np.float32)


@dataclass
class Trial:
    """A prepared trial: the scenario (world with the robot at the start) and the method."""

    scenario: Scenario
    method: Method
    robot: RobotConfig
    cfg: BenchConfig
    variant: str = ""


def make_trial(scenario: str, seed: int, method: str, cfg: BenchConfig, robot: RobotConfig | None = None,
               variant: str = "") -> Trial:
    robot = load_robot(cfg.robot) if robot is None else robot
    cols = {"columns": cfg.timing.lidar_columns} if cfg.timing.lidar_columns else {}  # 0: the preset's
    lidar = LidarConfig.from_robot(robot.lidar, rate_hz=cfg.timing.lidar_rate_hz, **cols)
    sc = make_scenario(scenario, seed, robot, lidar=lidar)
    return Trial(sc, make_method(method, robot, cfg), robot, cfg, variant)


def run_trial(trial: Trial, keep_every: int = 5, observer=None) -> TrialResult:
    """Run one trial to its end; ``keep_every``: keep every n-th tick's pose in the trajectory;
    ``observer(t_s, method, world)`` (optional) is called after every tick (figures, debugging)."""
    t_wall = time.perf_counter()
    sc, method, robot, cfg = trial.scenario, trial.method, trial.robot, trial.cfg
    world = sc.world
    tm, tr = cfg.timing, cfg.trial
    odom = OdometryModel(cfg.odometry, seed=sc.seed)  # the LIO-SAM stand-in, same error for every method
    dt = 1.0 / tm.control_rate_hz
    dt_ns = int(round(dt * NS))
    goal = np.asarray(sc.goal[:2], np.float64)
    start = np.asarray(sc.start[:2], np.float64)
    straight = float(np.hypot(*(goal - start)))
    limit_ns = int(tr.time_limit(straight) * NS)
    freeze = FreezeMonitor(tr.freeze_time_s, tr.stuck_radius, tr.oscillation_ratio)
    now = START_NS
    method.start(sc.waypoints, now)
    poses = [(0.0, *start)]
    prev_xy = start.copy()
    length = 0.0
    outcome, detail = "timeout", f"time limit {limit_ns / NS:.0f} s"
    T_est = None
    T_err = np.eye(4)
    tick = 0
    while now - START_NS <= limit_ns:
        s = world.state
        if tick % tm.ticks_per_lidar == 0:
            T_true = world.T_odom_base
            T_est = odom.update(T_true)
            T_err = T_est @ invert(T_true)  # the odometry error now, applied to the true pose until the next scan
            T_odom_lidar = T_est @ robot.T_base_lidar
            scan = world.lidar_scan(T_true @ robot.T_base_lidar, now)
            method.on_lidar(now, scan_points(scan), T_odom_lidar, T_est)
        if method.uses_camera and tick % tm.ticks_per_camera == 0:
            T_cam_true = world.T_odom_camera
            T_cam_est = T_est @ robot.T_base_camera
            stamp = now
            method.on_camera(now, lambda T=T_cam_true, st=stamp: world.render(method.camera, T, st).rgb, T_cam_est, T_est)
        est = T_est if T_est is not None else world.T_odom_base
        state = RobotState(float(est[0, 3]), float(est[1, 3]), float(yaw_of(est)), s.vx, s.vy, s.wz, now)
        cmd = np.asarray(method.command(now, state), np.float64)
        res = world.step(cmd, dt)
        now += dt_ns
        tick += 1
        xy = np.array([world.state.x, world.state.y])
        length += float(np.hypot(*(xy - prev_xy)))
        prev_xy = xy
        if tick % keep_every == 0:
            poses.append(((now - START_NS) / NS, *xy))
        if observer is not None:
            observer((now - START_NS) / NS, method, world)
        if res.collided and tr.stop_on_collision:
            outcome, detail = "collision", f"hit {', '.join(res.classes)} at ({xy[0]:.2f}, {xy[1]:.2f})"
            break
        est_xy = (T_err @ world.T_odom_base)[:2, 3]  # where the odometry places the robot now
        if float(np.hypot(*(goal - est_xy))) < tr.goal_tolerance:
            outcome, detail = "reached", ""
            break
        if method.failed_reason:
            outcome, detail = "frozen", method.failed_reason
            break
        why = freeze.update(now, float(xy[0]), float(xy[1]), float(world.state.yaw))
        if why:
            outcome, detail = "frozen", why
            break
    xy = np.array([world.state.x, world.state.y])
    if tuple(poses[-1][1:]) != tuple(xy):
        poses.append(((now - START_NS) / NS, *xy))
    stage_ms = {st.name: float(np.median(st.stats.wall_ms)) for st in method.stages if st.stats.wall_ms}
    stage_runs = {st.name: st.stats.runs for st in method.stages}
    stage_runs.update(method.stats())  # e.g. GSplat iterations per update
    est_end = (T_err @ world.T_odom_base)[:2, 3]
    return TrialResult(sc.name, sc.seed, method.name, robot.name, outcome, detail, (now - START_NS) / NS, length,
                       straight, time.perf_counter() - t_wall, np.asarray(poses, np.float64), stage_ms, stage_runs,
                       trial.variant, final_distance=float(np.hypot(*(goal - xy))),
                       odom_error=float(np.hypot(*(est_end - xy))))
