"""Simulated time around a scenario: fixed-rate physics, sensor schedule, odometry.

``Simulator.step(cmd)`` advances one physics tick and returns the sensor events that fall due at
the new time, in publishing order (odometry, LiDAR, camera). The ``sim`` node publishes them with
``/clock``; ``splatblox-sim-bag`` writes them to a bag. Everything is deterministic from the config.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from splatblox_ros.core.robot import RobotConfig, load_robot
from splatblox_ros.sim.lidar import LidarConfig
from splatblox_ros.sim.odometry import OdometryConfig, OdometryModel
from splatblox_ros.sim.render import Frame
from splatblox_ros.sim.scenarios import SCENARIOS, Scenario, make_scenario
from splatblox_ros.sim.world import StepResult


@dataclass(frozen=True)
class SimConfig:
    """Attributes:
    scenario: one of S1, S2, S3, S4, L1, L2.
    seed: scenario and sensor-noise seed (>= 0).
    robot: robot preset name (``config/robots/<robot>.yaml``) or YAML path.
    physics_rate_hz: [Hz] physics and command rate; sensor rates must divide it.
    lidar_rate_hz: [Hz] LiDAR scans (and odometry, LIO-SAM style).
    camera_rate_hz: [Hz] camera frames.
    lidar_columns: OS1 columns per scan (512, 1024 or 2048).
    lidar_range_noise: [m] LiDAR range noise (standard deviation).
    start_time_s: [s] simulated time of the first tick.
    odometry: drift and noise of the published odometry.
    """

    scenario: str = "S3"
    seed: int = 0
    robot: str = "ghost"
    physics_rate_hz: float = 50.0
    lidar_rate_hz: float = 10.0
    camera_rate_hz: float = 10.0
    lidar_columns: int = 1024
    lidar_range_noise: float = 0.02
    start_time_s: float = 100.0
    odometry: OdometryConfig = field(default_factory=OdometryConfig)

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIOS:
            raise ValueError(f"scenario must be one of {SCENARIOS}, got {self.scenario!r}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if not 1.0 <= self.physics_rate_hz <= 1000.0:
            raise ValueError(f"physics_rate_hz must be in [1, 1000] Hz, got {self.physics_rate_hz}")
        for name in ("lidar_rate_hz", "camera_rate_hz"):
            r = getattr(self, name)
            ticks = self.physics_rate_hz / r if r > 0 else 0.0
            if not (0 < r <= self.physics_rate_hz) or abs(ticks - round(ticks)) > 1e-6:
                raise ValueError(f"{name} must be in (0, physics_rate_hz={self.physics_rate_hz}] Hz and divide it, got {r}")
        if self.lidar_columns not in (512, 1024, 2048):
            raise ValueError(f"lidar_columns must be 512, 1024 or 2048, got {self.lidar_columns}")
        if not 0.0 <= self.lidar_range_noise <= 1.0:
            raise ValueError(f"lidar_range_noise must be in [0, 1] m, got {self.lidar_range_noise}")
        if not 0.0 <= self.start_time_s <= 1e9:
            raise ValueError(f"start_time_s must be in [0, 1e9] s, got {self.start_time_s}")


@dataclass(frozen=True)
class OdometryEvent:
    """stamp_ns; T_odom_base: estimated pose (4x4); twist: body (vx, vy, vz, wx, wy, wz); T_true: true pose."""

    stamp_ns: int
    T_odom_base: np.ndarray
    twist: tuple
    T_true: np.ndarray


@dataclass(frozen=True)
class LidarEvent:
    """stamp_ns; scan: [beams, columns] ``OS1_DTYPE`` in the LiDAR frame."""

    stamp_ns: int
    scan: np.ndarray


@dataclass(frozen=True)
class CameraEvent:
    """stamp_ns; frame: rgb, ground-truth class image and depth."""

    stamp_ns: int
    frame: Frame


class Simulator:
    """A scenario advancing in simulated time."""

    def __init__(self, cfg: SimConfig | None = None, robot: RobotConfig | None = None) -> None:
        self.cfg = SimConfig() if cfg is None else cfg
        self.robot = load_robot(self.cfg.robot) if robot is None else robot
        lidar = LidarConfig.from_robot(self.robot.lidar, columns=self.cfg.lidar_columns, range_noise=self.cfg.lidar_range_noise,
                                       rate_hz=self.cfg.lidar_rate_hz)
        self.scenario: Scenario = make_scenario(self.cfg.scenario, self.cfg.seed, self.robot, lidar=lidar)
        self.world = self.scenario.world
        self.camera = self.robot.camera_model()
        self.odometry = OdometryModel(self.cfg.odometry, seed=self.cfg.seed)
        self.dt_ns = int(round(1e9 / self.cfg.physics_rate_hz))
        self._lidar_every = int(round(self.cfg.physics_rate_hz / self.cfg.lidar_rate_hz))
        self._camera_every = int(round(self.cfg.physics_rate_hz / self.cfg.camera_rate_hz))
        self.tick = 0
        self.t0_ns = int(round(self.cfg.start_time_s * 1e9))
        self.collisions = 0
        self.last_step: StepResult | None = None

    @property
    def now_ns(self) -> int:
        return self.t0_ns + self.tick * self.dt_ns

    @property
    def dt(self) -> float:
        return self.dt_ns * 1e-9

    def sense(self) -> list:
        """Sensor events due at the current tick (odometry and LiDAR on LiDAR ticks, camera on camera ticks)."""
        events: list = []
        t = self.now_ns
        if self.tick % self._lidar_every == 0:
            T_true = self.world.T_odom_base
            s = self.world.state
            events.append(OdometryEvent(t, self.odometry.update(T_true), (s.vx, s.vy, 0.0, 0.0, 0.0, s.wz), T_true))
            events.append(LidarEvent(t, self.world.lidar_scan(T_true @ self.robot.T_base_lidar, t)))
        if self.tick % self._camera_every == 0:
            events.append(CameraEvent(t, self.world.render(self.camera, self.world.T_odom_camera, t)))
        return events

    def step(self, cmd) -> list:
        """Advance one physics tick under ``cmd`` = (vx, vy, wz) and return the events due then."""
        self.last_step = self.world.step(cmd, self.dt)
        self.collisions += int(self.last_step.collided)
        self.tick += 1
        return self.sense()


class PathFollower:
    """Pure pursuit along a path [K, 2] at a cruise speed: the scripted drive of the bags.

    Heads the robot along the path (vx, wz; an omni robot keeps vy = 0) and slows near the end.
    """

    def __init__(self, path: np.ndarray, speed: float = 0.8, lookahead: float = 0.8, wz_gain: float = 2.0) -> None:
        if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
            raise ValueError(f"path must be [K >= 2, 2], got {path.shape}")
        self.path = np.asarray(path, np.float64)
        self.speed, self.lookahead, self.wz_gain = speed, lookahead, wz_gain
        seg = np.linalg.norm(np.diff(self.path, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self._progress = 0.0

    def command(self, x: float, y: float, yaw: float) -> tuple[float, float, float]:
        """(vx, vy, wz) towards the lookahead point from pose (x, y, yaw)."""
        d = np.linalg.norm(self.path - np.array([x, y]), axis=1)
        near = self.s >= self._progress - 0.5  # never jump back along the path
        i = int(np.argmin(np.where(near, d, np.inf)))
        self._progress = max(self._progress, float(self.s[i]))
        remaining = self.s[-1] - self._progress
        target_s = min(self.s[-1], self._progress + self.lookahead)
        tx, ty = np.interp(target_s, self.s, self.path[:, 0]), np.interp(target_s, self.s, self.path[:, 1])
        heading = np.arctan2(ty - y, tx - x)
        err = float(np.arctan2(np.sin(heading - yaw), np.cos(heading - yaw)))
        v = self.speed * max(0.0, np.cos(err)) * min(1.0, remaining / 0.8 + 0.1)
        if remaining < 0.05:
            v = 0.0
        return float(v), 0.0, float(self.wz_gain * err)
