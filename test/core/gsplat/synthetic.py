"""A small ray-cast synthetic scene for the gsplat tests: ground with a cost pattern, boxes, a moving robot.

Odom frame: x forward, y left, z up. The LiDAR is an OS1-32-like spinning sensor (32 beams over
+-16.6 deg, ``n_azimuth`` columns); the camera is a forward-looking pinhole (optionally distorted)
tilted down by ``pitch_deg``. Both sit on the robot, which drives along +x.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.transforms import apply
from splatblox_ros.sim import CLASS_TABLE, SKY_ID
from splatblox_ros.sim.scenarios import make_scenario

# Axis-aligned boxes: (min corner, max corner, cost).
DEFAULT_BOXES = (
    ((6.0, 1.5, 0.0), (6.8, 2.3, 2.0), 1.0),  # a "tree trunk"
    ((8.0, -2.5, 0.0), (9.5, -1.0, 0.8), 0.35),  # a "bush"
    ((11.0, 0.5, 0.0), (11.6, 1.1, 1.5), 0.9),
)


def ground_cost(xy: np.ndarray) -> np.ndarray:
    """Cost [N] of the ground at xy [N, 2]: a low-cost path |y| < 1.2 m, grass beside it, a gravel patch."""
    x, y = xy[:, 0], xy[:, 1]
    c = np.where(np.abs(y) < 1.2, 0.1, 0.6)
    c = np.where((x > 9.5) & (x < 12.0) & (y < -1.2), 0.3, c)
    return c


@dataclass
class Scene:
    boxes: tuple = DEFAULT_BOXES
    camera: CameraModel = field(default_factory=lambda: CameraModel.from_fov(320, 240, 90.0))
    lidar_height: float = 0.8
    camera_height: float = 0.7
    pitch_deg: float = 12.0
    n_beams: int = 32
    n_azimuth: int = 1024
    max_range: float = 40.0

    def raycast(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest hit distance [R] (inf when none) and cost [R] (NaN when none) of rays [R, 3] (odom)."""
        R = dirs.shape[0]
        best = np.full(R, np.inf)
        cost = np.full(R, np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_ground = np.where(dirs[:, 2] < -1e-9, -origins[:, 2] / dirs[:, 2], np.inf)
        hit = t_ground < best
        best = np.where(hit, t_ground, best)
        p = origins + np.where(hit, best, 0.0)[:, None] * dirs
        cost = np.where(hit, ground_cost(p[:, :2]), cost)
        for lo, hi, c in self.boxes:  # a few boxes, each tested against all rays at once
            lo, hi = np.asarray(lo), np.asarray(hi)
            with np.errstate(divide="ignore", invalid="ignore"):
                t1 = (lo - origins) / dirs
                t2 = (hi - origins) / dirs
            tmin = np.nanmax(np.minimum(t1, t2), axis=1)
            tmax = np.nanmin(np.maximum(t1, t2), axis=1)
            t = np.where((tmax >= np.maximum(tmin, 0)) & (tmin > 0), tmin, np.inf)
            closer = t < best
            best = np.where(closer, t, best)
            cost = np.where(closer, c, cost)
        far = best > self.max_range
        best[far] = np.inf
        cost[far] = np.nan
        return best, cost

    def robot_pose(self, x: float, y: float = 0.0, yaw: float = 0.0) -> np.ndarray:
        T = np.eye(4)
        c, s = np.cos(yaw), np.sin(yaw)
        T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        T[:3, 3] = [x, y, 0.0]
        return T

    def T_odom_cam(self, T_odom_base: np.ndarray) -> np.ndarray:
        """Camera optical frame in odom: base x forward -> optical z, pitched down."""
        p = np.radians(self.pitch_deg)
        R_base_optical = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float)
        R_pitch = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])  # about base y
        T = np.eye(4)
        T[:3, :3] = R_pitch @ R_base_optical
        T[:3, 3] = [0.2, 0.0, self.camera_height]
        return T_odom_base @ T

    def lidar_scan(self, T_odom_base: np.ndarray, noise: float = 0.0, rng=None) -> np.ndarray:
        """Points [M, 3] float32 in odom (finite hits only) of an n_beams x n_azimuth scan."""
        el = np.radians(np.linspace(-16.6, 16.6, self.n_beams))
        az = np.linspace(-np.pi, np.pi, self.n_azimuth, endpoint=False)
        E, A = np.meshgrid(el, az, indexing="ij")
        d_base = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
        d = d_base @ T_odom_base[:3, :3].T
        o = np.broadcast_to(T_odom_base[:3, :3] @ [0, 0, self.lidar_height] + T_odom_base[:3, 3], d.shape)
        t, _ = self.raycast(o, d)
        ok = np.isfinite(t)
        pts = o[ok] + t[ok, None] * d[ok]
        if noise > 0:
            pts = pts + (rng or np.random.default_rng(0)).normal(0.0, noise, pts.shape)
        return pts.astype(np.float32)

    def cost_image(self, T_odom_cam: np.ndarray) -> np.ndarray:
        """[H, W] float32 ground-truth cost image of the camera (NaN where a ray hits nothing)."""
        rays = self.camera.pixel_rays().reshape(-1, 3)
        d = rays / np.linalg.norm(rays, axis=1, keepdims=True)
        d = d @ T_odom_cam[:3, :3].T
        o = np.broadcast_to(T_odom_cam[:3, 3], d.shape)
        _, c = self.raycast(o, d)
        return c.reshape(self.camera.height, self.camera.width).astype(np.float32)

    def frame(self, x: float, y: float = 0.0, yaw: float = 0.0, stamp_ns: int = 0, noise: float = 0.0):
        """``(points_odom, stamp_ns, cost_image, camera, T_odom_cam)``: the arguments of ``GaussianMapper.integrate``."""
        T_ob = self.robot_pose(x, y, yaw)
        T_oc = self.T_odom_cam(T_ob)
        return self.lidar_scan(T_ob, noise), stamp_ns, self.cost_image(T_oc), self.camera, T_oc


def s4_frames(count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray, CameraModel, np.ndarray]]:
    """``count`` simulator S4 frames (seed 0) at poses round the start drawn with ``seed``:
    (scan points in odom [N, 3] float32, ground-truth cost image with NaN sky, camera, T_odom_cam)."""
    robot = load_robot("ghost")
    sc = make_scenario("S4", 0, robot)
    w, cam = sc.world, robot.camera_model()
    x0, y0, _ = sc.start
    rng = np.random.default_rng(seed)
    frames = []
    for k in range(count):
        w.place_robot(robot, x0 + 0.6 * k, y0 + rng.uniform(-1.0, 1.0), rng.uniform(-0.6, 0.6))
        scan = w.lidar_scan(w.T_odom_lidar, k * 100_000_000)
        pts = np.stack([scan["x"], scan["y"], scan["z"]], -1).reshape(-1, 3)
        pts = apply(w.T_odom_lidar, pts[np.isfinite(pts).all(axis=1)]).astype(np.float32)
        fr = w.render(cam, w.T_odom_camera, k * 100_000_000)
        cost = CLASS_TABLE.cost[fr.class_id].astype(np.float32)
        cost[fr.class_id == SKY_ID] = np.nan
        frames.append((pts, cost, cam, w.T_odom_camera.copy()))
    return frames


def random_gaussians(n: int, seed: int, dtype, stack: int = 0):
    """Random Gaussians 2-6 m in front of the camera, plus ``stack`` opaque ones one behind the other on the axis."""
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g, dtype=dtype) * torch.tensor([1.2, 0.9, 0.6], dtype=dtype)
    means[:, 2] += 4.0
    quats = torch.randn(n, 4, generator=g, dtype=dtype)
    scales = torch.rand(n, 3, generator=g, dtype=dtype) * 0.3 + 0.03
    opac = torch.rand(n, generator=g, dtype=dtype) * 0.85 + 0.1
    costs = torch.rand(n, generator=g, dtype=dtype)
    if stack:
        sm = torch.zeros(stack, 3, dtype=dtype)
        sm[:, :2] = 0.05 * torch.randn(stack, 2, generator=g, dtype=dtype)
        sm[:, 2] = 1.0 + 0.1 * torch.arange(stack, dtype=dtype)
        means = torch.cat([means, sm])
        quats = torch.cat([quats, torch.randn(stack, 4, generator=g, dtype=dtype)])
        scales = torch.cat([scales, 0.3 + 0.2 * torch.rand(stack, 3, generator=g, dtype=dtype)])
        opac = torch.cat([opac, 0.9 + 0.099 * torch.rand(stack, generator=g, dtype=dtype)])
        costs = torch.cat([costs, torch.rand(stack, generator=g, dtype=dtype)])
    return means, quats, scales, opac, costs
