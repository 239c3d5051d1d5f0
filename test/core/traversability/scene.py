"""A small self-consistent LiDAR + cost-image scene for the mapper tests (besides the simulator).

Dense surface points of flat ground (cost 0.1), a rigid pillar (cost 1) and a patch of tall grass
(cost 0.75, the segmentation's high-resistance class, volumetric). The "scan" is those points in
the LiDAR frame; the cost image is their
z-buffered projection into the camera, so every scan point that the camera sees gets exactly the
cost of its own surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.transforms import apply, invert

PILLAR = (3.0, 0.6, 0.2)  # x, y, radius [m], odom
GRASS = (2.5, -1.5, 0.5)  # x, y, radius [m], odom, 0.7 m tall


@dataclass
class Frame:
    points_odom: np.ndarray  # [N, 3] float32
    cost_of_point: np.ndarray  # [N] float32


def scene_points(seed: int = 0) -> Frame:
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(-1.0, 7.0, 0.04), np.arange(-5.0, 5.0, 0.04))
    ground = np.stack([gx.ravel(), gy.ravel(), rng.normal(0, 0.005, gx.size)], 1)
    px, py, pr = PILLAR
    a, z = np.meshgrid(np.linspace(0, 2 * np.pi, 64, endpoint=False), np.arange(0.0, 1.5, 0.02))
    pillar = np.stack([px + pr * np.cos(a.ravel()), py + pr * np.sin(a.ravel()), z.ravel()], 1)
    inside = np.hypot(ground[:, 0] - px, ground[:, 1] - py) > pr
    ground = ground[inside]
    qx, qy, qr = GRASS
    n = 20_000
    ang, rad = rng.uniform(0, 2 * np.pi, n), qr * np.sqrt(rng.uniform(0, 1, n))
    grass = np.stack([qx + rad * np.cos(ang), qy + rad * np.sin(ang), rng.uniform(0.0, 0.7, n)], 1)
    pts = np.concatenate([ground, pillar, grass]).astype(np.float32)
    cost = np.concatenate([np.full(len(ground), 0.1), np.ones(len(pillar)), np.full(n, 0.75)]).astype(np.float32)
    return Frame(pts, cost)


def cost_image(frame: Frame, camera: CameraModel, T_odom_cam: np.ndarray) -> np.ndarray:
    """[H, W] float32 cost image: nearest surface point per pixel, NaN where none."""
    pc = apply(invert(T_odom_cam), frame.points_odom)
    uv, valid = camera.project(pc)
    img = np.full((camera.height, camera.width), np.nan, dtype=np.float32)
    u = np.rint(uv[valid, 0]).astype(np.int64)
    v = np.rint(uv[valid, 1]).astype(np.int64)
    order = np.argsort(-pc[valid, 2])  # far first; near points overwrite
    img[v[order], u[order]] = frame.cost_of_point[valid][order]
    return img
