"""The compared navigation methods, each built from the same cores the nodes run.

- ``dwa``: the dynamic window approach (``navbench.dwa``) on a laser scan made from the LiDAR's
  obstacle band (points 0.15-1.0 m above the ground, in base_link; base_link sits on the ground).
- ``lidar_esdf``: the LiDAR ESDF core's map (cropped to the published window) -> Nav2 costmap ->
  MPPI follower (the paper's "Nvblox with LiDAR"; what the ``lidar_esdf`` + ``mppi_follower`` nodes do).
- ``ours_means`` / ``ours_all``: segmentation -> GSplat cost volume -> front-region ESDF, fused with
  the same LiDAR ESDF (``core.fusion``) -> the same costmap and MPPI follower, with Gaussian sample
  fraction 0 (means only) or the shipped one (all points).

The local map (LiDAR ESDF, cost volume, fusion, costmaps) is ``core.pipeline.LocalMapPipeline``,
the steps the nodes and ``splatblox-frame`` run, built from one ``LocalMapConfig``.

Every setting of the LiDAR ESDF, segmentation, mapper, fusion, inflation and follower is the
shipped one, read from config/*.yaml (``navbench.shipped``); the benchmark adds only the robot
preset, the sensor rates and resolutions, and the ablation knobs of ``MethodConfig``.

Every method sees the world only through the sensors (scans, camera frames) and odometry; the
runner (``navbench.runner``) owns the world, the clock and the metrics. Mapping stages run at
their modelled rates (``navbench.stages``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi import FollowerState, Goal, MppiController, RobotState
from splatblox_ros.core.pipeline import LocalMapConfig, LocalMapPipeline, scan_in_odom
from splatblox_ros.core.robot import RobotConfig
from splatblox_ros.core.transforms import apply, invert
from splatblox_ros.navbench.config import METHODS, BenchConfig
from splatblox_ros.navbench.corruption import PersistentBlobs, corrupt_classes
from splatblox_ros.navbench.dwa import DwaConfig, DwaPlanner, laserscan_from_points
from splatblox_ros.navbench.shipped import ShippedConfig, load_shipped
from splatblox_ros.navbench.stages import Stage


class Method:
    """What the runner drives. Subclasses override the sensor hooks and ``command``."""

    name = "base"
    uses_camera = False

    def __init__(self, robot: RobotConfig, cfg: BenchConfig) -> None:
        self.robot = robot
        self.cfg = cfg
        self.stages: list[Stage] = []
        self.failed_reason = ""  # set when the method itself gives up (e.g. MPPI state failed)

    def start(self, waypoints: np.ndarray, now_ns: int) -> None:
        """The mission: waypoints [K, 2] (odom, the last one the final goal)."""
        raise NotImplementedError

    def on_lidar(self, now_ns: int, points_lidar: np.ndarray, T_odom_lidar: np.ndarray, T_odom_base: np.ndarray) -> None:
        """A scan ([N, 3] float32, lidar frame, finite returns only) with its pose at the stamp."""

    def on_camera(self, now_ns: int, render, T_odom_cam: np.ndarray, T_odom_base: np.ndarray) -> None:
        """A camera frame: ``render()`` returns its RGB [H, W, 3] uint8 (rendered only if used)."""

    def command(self, now_ns: int, state: RobotState) -> np.ndarray:
        """(vx, vy, wz) [m/s, m/s, rad/s] in base_link for this control tick."""
        raise NotImplementedError

    def debug(self) -> dict:
        """Latest internals for figures (costmap, plan) - optional."""
        return {}

    def stats(self) -> dict:
        """Method-specific figures for the trial record (e.g. GSplat iterations per update) - optional."""
        return {}


# ----------------------------------------------------------------------------------------- DWA


class DwaMethod(Method):
    """DWA on the LiDAR's obstacle band, one cycle per scan (the command is held between scans)."""

    name = "dwa"

    def __init__(self, robot: RobotConfig, cfg: BenchConfig) -> None:
        super().__init__(robot, cfg)
        lim = robot.limits
        self.dwa_cfg = DwaConfig(control_period=1.0 / cfg.timing.lidar_rate_hz)
        self.planner = DwaPlanner(self.dwa_cfg, lim.vx_max, 0.0, lim.wz_max, lim.ax_max, lim.az_max,
                                  robot.circumscribed_radius)
        self.stage = Stage("dwa", self._cycle, cfg.timing.dwa_latency_s, cfg.timing.measured_latency)
        self.stages = [self.stage]
        self._cmd = np.zeros(3)
        self._waypoints = np.zeros((0, 2))
        self._index = 0
        self._state: RobotState | None = None
        self._T_base_lidar = robot.T_base_lidar

    def start(self, waypoints: np.ndarray, now_ns: int) -> None:
        self._waypoints = np.asarray(waypoints, np.float64).reshape(-1, 2)
        self._index = 0

    def on_lidar(self, now_ns, points_lidar, T_odom_lidar, T_odom_base) -> None:
        self.stage.submit(now_ns, now_ns, (points_lidar, T_odom_base))

    def _cycle(self, stamp_ns: int, payload) -> np.ndarray:
        points_lidar, T_odom_base = payload
        pts = apply(self._T_base_lidar, points_lidar)  # base_link: on the ground, z = height above it
        ranges = laserscan_from_points(pts, pts[:, 2], self.dwa_cfg)
        goal = self._waypoints[self._index]
        g = apply(invert(T_odom_base), np.array([[goal[0], goal[1], T_odom_base[2, 3]]]))[0, :2]
        s = self._state
        v, w = (0.0, 0.0) if s is None else (s.vx, s.wz)
        v_cmd, w_cmd, _ = self.planner.compute(v, w, g, ranges)
        return np.array([v_cmd, 0.0, w_cmd])

    def command(self, now_ns: int, state: RobotState) -> np.ndarray:
        self._state = state
        xy = np.array([state.x, state.y])
        while self._index < len(self._waypoints) - 1 and np.hypot(*(self._waypoints[self._index] - xy)) < self.cfg.trial.waypoint_tolerance:
            self._index += 1
        for _, cmd in self.stage.poll(now_ns):
            self._cmd = cmd
        return self._cmd


# ---------------------------------------------------------------------------------------- MPPI


class LidarEsdfMethod(Method):
    """LiDAR ESDF -> costmap -> MPPI (the paper's Nvblox-with-LiDAR baseline)."""

    name = "lidar_esdf"

    def __init__(self, robot: RobotConfig, cfg: BenchConfig) -> None:
        super().__init__(robot, cfg)
        self.shipped: ShippedConfig = load_shipped(cfg.method.config_dir)
        sh = self.shipped
        self.local_map = LocalMapPipeline(self._local_map_config(), robot.height)
        self.lidar = self.local_map.lidar  # built now, not in the first scan's (timed) stage
        # the scenario's robot; every other follower setting as shipped (the runner sets the control rate)
        mppi = replace(sh.mppi, robot=robot.name)
        self.ctrl = MppiController(mppi, robot)
        t = cfg.timing
        self.lidar_stage = Stage("lidar_esdf", self._integrate, t.lidar_esdf_latency_s, t.measured_latency)
        self.stages = [self.lidar_stage]
        self.costmap: Grid2D | None = None

    def _local_map_config(self) -> LocalMapConfig:
        """The shipped local map (every node's YAML) with the scenario's robot footprint and front region."""
        sh, r, front = self.shipped, self.robot.inscribed_radius, self.robot.front_region.fields()
        return LocalMapConfig(lidar_esdf=sh.lidar_esdf, lidar_publish_size=sh.lidar_publish_size,
                              lidar_inflation=sh.inflation("lidar_esdf", r), mapper=sh.mapper, gsplat=sh.gsplat,
                              traversability=replace(sh.traversability, **front), ground=sh.ground,
                              fusion=replace(sh.fusion, **front),
                              fusion_inflation=sh.inflation("esdf_fusion", r))

    @property
    def esdf_mapper(self):
        """The LiDAR ESDF core (``LidarEsdfMapper``)."""
        return self.lidar.mapper

    def start(self, waypoints: np.ndarray, now_ns: int) -> None:
        self.ctrl.set_waypoints([Goal(float(x), float(y)) for x, y in np.asarray(waypoints).reshape(-1, 2)], now_ns)

    def on_lidar(self, now_ns, points_lidar, T_odom_lidar, T_odom_base) -> None:
        self.lidar_stage.submit(now_ns, now_ns, (points_lidar, T_odom_lidar, T_odom_base))

    def _integrate(self, stamp_ns: int, payload):
        points_lidar, T_odom_lidar, T_odom_base = payload
        self.lidar.integrate(points_lidar, T_odom_lidar, stamp_ns)
        return self._on_lidar_esdf(stamp_ns, self.lidar.esdf(T_odom_base[:2, 3]), T_odom_base)  # the node's window

    def _on_lidar_esdf(self, stamp_ns: int, esdf: Grid2D, T_odom_base: np.ndarray):
        return self.lidar.costmap(esdf)

    def _costmaps(self, now_ns: int) -> list[tuple[int, Grid2D]]:
        return self.lidar_stage.poll(now_ns)

    def command(self, now_ns: int, state: RobotState) -> np.ndarray:
        for stamp, grid in self._costmaps(now_ns):
            self.costmap = grid
            self.ctrl.set_costmap(grid, stamp)
        cmd, info = self.ctrl.compute(state, now_ns)
        self.last_info = info
        if self.ctrl.state == FollowerState.FAILED and not self.failed_reason:
            self.failed_reason = f"MPPI follower failed: {info.reason}"
        return cmd

    def debug(self) -> dict:
        info = getattr(self, "last_info", None)
        return {"costmap": self.costmap, "plan": None if self.ctrl.plan is None else self.ctrl.plan.path,
                "reason": "" if info is None else f"{info.state.value}: {info.reason}",
                "optimal_path": None if info is None else info.optimal_path}


class SplatbloxMethod(LidarEsdfMethod):
    """Segmentation -> GSplat cost volume -> front ESDF, fused with the LiDAR ESDF -> costmap -> MPPI."""

    name = "ours_all"
    uses_camera = True

    def __init__(self, robot: RobotConfig, cfg: BenchConfig) -> None:
        super().__init__(robot, cfg)
        from splatblox_ros.core.segmentation import make_segmenter  # noqa: PLC0415

        m, t, sh = cfg.method, cfg.timing, self.shipped
        cam = robot.camera_model()
        self.camera = cam.scaled(t.camera_width, t.camera_height) if t.camera_width else cam
        self.mapper = self.local_map.traversability
        self.segmenter = make_segmenter(sh.segmentation)
        self.gsplat_stage = Stage("gsplat", self._map, t.gsplat_latency_s, t.measured_latency)
        self.fusion_stage = Stage("fusion", self._fuse, t.fusion_latency_s, t.measured_latency)
        self.stages = [self.lidar_stage, self.gsplat_stage, self.fusion_stage]
        self._last_scan: tuple[int, np.ndarray, np.ndarray] | None = None  # (stamp, points odom, T_odom_base)
        self._gsplat_esdf: Grid2D | None = None
        self._gsplat_stamp: int | None = None
        self._corrupt_rng = np.random.default_rng([m.corruption.seed, 9])
        self._blobs = PersistentBlobs(m.corruption, np.random.default_rng([m.corruption.seed, 10]))
        self.fused = None
        self.updates: list[tuple[int, float, str]] = []  # per GSplat update: (iterations, optimise ms, stop)

    def _local_map_config(self) -> LocalMapConfig:
        """The shipped local map with the ablation knobs of ``MethodConfig``."""
        base, m = super()._local_map_config(), self.cfg.method
        gs = base.gsplat
        if not m.optimisation:
            gs = replace(gs, max_iterations=0)
        if m.gsplat_budget == "iterations":  # every update runs max_iterations (deterministic); else the shipped budget
            gs = replace(gs, update_budget_s=3600.0)
        trav, fusion = base.traversability, base.fusion
        if m.front_depth:
            trav, fusion = replace(trav, front_depth=m.front_depth), replace(fusion, front_depth=m.front_depth)
        return replace(base, mapper=replace(base.mapper, sample_fraction=m.sample_fraction), gsplat=gs,
                       traversability=trav, fusion=fusion)

    @property
    def gsplat_cfg(self):
        """The GSplatConfig the cost volume runs."""
        return self.local_map.cfg.gsplat

    @property
    def fusion_cfg(self):
        """The FusionConfig of the fusion step."""
        return self.local_map.fusion.cfg

    def stats(self) -> dict:
        """Optimisation iterations per GSplat update (mean) and the median wall time of ``optimise`` [ms]."""
        if not self.updates:
            return {}
        it = np.array([u[0] for u in self.updates], float)
        ms = np.array([u[1] for u in self.updates], float)
        return {"gsplat_iterations_mean": float(it.mean()), "gsplat_optimise_ms": float(np.nanmedian(ms)),
                "gsplat_budget_stops": int(sum(u[2] == "budget" for u in self.updates))}

    def on_lidar(self, now_ns, points_lidar, T_odom_lidar, T_odom_base) -> None:
        super().on_lidar(now_ns, points_lidar, T_odom_lidar, T_odom_base)
        self._last_scan = (now_ns, scan_in_odom(points_lidar, T_odom_lidar), T_odom_base)

    def on_camera(self, now_ns, render, T_odom_cam, T_odom_base) -> None:
        if self._last_scan is None:
            return
        self.gsplat_stage.submit(now_ns, now_ns, (render, T_odom_cam, self._last_scan))

    def _segment(self, rgb: np.ndarray, stamp_ns: int, T_odom_cam: np.ndarray, T_odom_base: np.ndarray) -> np.ndarray:
        seg = self.segmenter.segment(rgb)
        corr = self.cfg.method.corruption
        self._confidence = None if corr.active else seg.score  # the node graph's evidence weight (#19)
        if not corr.active:
            return seg.cost_image
        table = self.segmenter.table
        cls = self._blobs.apply(seg.class_image, len(table.costs), self.camera, T_odom_cam, stamp_ns, float(T_odom_base[2, 3]))
        cls = corrupt_classes(cls, len(table.costs), corr, self._corrupt_rng)
        return table.cost_of(cls)

    def _map(self, stamp_ns: int, payload):
        render, T_odom_cam, (scan_stamp, pts_odom, T_odom_base) = payload
        cost = self._segment(render(), stamp_ns, T_odom_cam, T_odom_base)
        up = self.mapper.update(pts_odom, scan_stamp, T_odom_base, cost, self.camera, T_odom_cam,
                                confidence_image=self._confidence)
        self.updates.append((up.iterations, up.timings_ms.get("optimise", float("nan")), up.optimise_stop))
        return up.grids.esdf

    def _on_lidar_esdf(self, stamp_ns, esdf, T_odom_base):
        return (esdf, T_odom_base)  # the fusion stage makes the costmap

    def _fuse(self, stamp_ns: int, payload) -> Grid2D:
        esdf, T_odom_base = payload
        fused = self.local_map.fusion(esdf, stamp_ns, self._gsplat_esdf, self._gsplat_stamp, T_odom_base)
        self.fused = fused.fusion
        return fused.costmap

    def _costmaps(self, now_ns: int) -> list[tuple[int, Grid2D]]:
        for stamp, grid in self.gsplat_stage.poll(now_ns):
            self._gsplat_esdf, self._gsplat_stamp = grid, stamp
        for stamp, payload in self.lidar_stage.poll(now_ns):
            self.fusion_stage.submit(now_ns, stamp, payload)
        return self.fusion_stage.poll(now_ns)


def make_method(name: str, robot: RobotConfig, cfg: BenchConfig) -> Method:
    """One of ``METHODS``; ``ours_means`` / ``ours_all`` set ``cfg.method.sample_fraction`` to 0 / the
    shipped ``mapper.sample_fraction``, unless the caller asks for an ablation value via ``ours``
    (the fraction as given)."""
    if name == "dwa":
        return DwaMethod(robot, cfg)
    if name == "lidar_esdf":
        return LidarEsdfMethod(robot, cfg)
    if name in ("ours_means", "ours_all", "ours"):
        if name != "ours":
            shipped = load_shipped(cfg.method.config_dir).mapper.sample_fraction
            cfg = replace(cfg, method=replace(cfg.method, sample_fraction=0.0 if name == "ours_means" else shipped))
        m = SplatbloxMethod(robot, cfg)
        m.name = name
        return m
    raise ValueError(f"method must be one of {METHODS} (or 'ours' for ablations), got {name!r}")


__all__ = ["DwaMethod", "LidarEsdfMethod", "Method", "SplatbloxMethod", "make_method"]
