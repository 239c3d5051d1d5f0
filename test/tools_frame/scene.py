"""A synthetic frame built in code: flat ground ahead of a forward-looking camera, one box."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.transforms import apply, invert, make_transform
from splatblox_ros.datasets.calib import FrameCalib, write_calib_yaml

#: camera optical frame <- LiDAR (x forward, z up): optical z = LiDAR x, optical x = -LiDAR y, optical y = -LiDAR z
R_CAM_LIDAR = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
T_CAM_LIDAR = make_transform(R_CAM_LIDAR, (0.0, -0.1, -0.05))
LIDAR_HEIGHT = 1.0
BOX_LO = np.array([5.0, -0.6, -LIDAR_HEIGHT])  # LiDAR frame [m]
BOX_HI = np.array([6.0, 0.6, 0.2])
WIDTH, HEIGHT = 320, 240


def camera() -> CameraModel:
    return CameraModel.from_fov(WIDTH, HEIGHT, 90.0)


def scene_points(rng: np.random.Generator, front_only: bool = True) -> np.ndarray:
    """[N, 3] float32 LiDAR points: ground at z = -LIDAR_HEIGHT in a 50-degree wedge ahead (or all
    around), and the surface of the box (its faces towards the sensor)."""
    n = 20000
    x = rng.uniform(1.0, 12.0, n)
    y = rng.uniform(-0.45, 0.45, n) * x if front_only else rng.uniform(-12, 12, n)
    ground = np.column_stack([x, y, np.full(n, -LIDAR_HEIGHT)])
    # no ground under the box nor in its shadow (behind it as seen from the sensor)
    shadow = (ground[:, 0] >= BOX_LO[0]) & (np.abs(ground[:, 1]) <= ground[:, 0] * BOX_HI[1] / BOX_LO[0])
    ground = ground[~shadow]
    m = 4000
    front = np.column_stack([np.full(m, BOX_LO[0]), rng.uniform(BOX_LO[1], BOX_HI[1], m), rng.uniform(BOX_LO[2], BOX_HI[2], m)])
    top = np.column_stack([rng.uniform(BOX_LO[0], BOX_HI[0], m), rng.uniform(BOX_LO[1], BOX_HI[1], m), np.full(m, BOX_HI[2])])
    return np.concatenate([ground, front, top]).astype(np.float32)


def box_label_image(cam: CameraModel, T_cam_lidar: np.ndarray) -> np.ndarray:
    """[H, W] uint8: 2 on the box's 2D bounding box, 1 (ground) elsewhere."""
    corners = np.array([[x, y, z] for x in (BOX_LO[0], BOX_HI[0]) for y in (BOX_LO[1], BOX_HI[1]) for z in (BOX_LO[2], BOX_HI[2])])
    uv, _ = cam.project(apply(T_cam_lidar, corners))
    lab = np.ones((cam.height, cam.width), np.uint8)
    u0, v0 = np.clip(np.floor(uv.min(axis=0)).astype(int), 0, None)
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int)
    lab[v0 : v1 + 1, u0 : u1 + 1] = 2
    return lab


def write_scene(folder: Path, inverted: bool = False, behind: bool = False, seed: int = 0,
                T_base_lidar: np.ndarray | None = None) -> dict[str, Path]:
    """Write points.npy, image.png, labels.png, costs.yaml, calib.yaml, config.yaml into ``folder``.

    The scene is built in the base frame (x forward, z up, the LiDAR 1 m up at the origin). With
    ``T_base_lidar`` the points are stored in that LiDAR frame and the calibration says so."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    pts = scene_points(rng)
    if behind:
        pts = pts * np.array([-1.0, 1.0, 1.0], np.float32)
    T_bl = np.eye(4) if T_base_lidar is None else np.asarray(T_base_lidar, dtype=np.float64)
    pts = apply(invert(T_bl), pts.astype(np.float64)).astype(np.float32)  # base -> LiDAR frame
    cam = camera()
    np.save(folder / "points.npy", pts)
    lab = box_label_image(cam, T_CAM_LIDAR)
    img = np.where(lab[..., None] == 2, np.array([200, 40, 40], np.uint8), np.array([90, 160, 60], np.uint8))
    cv2.imwrite(str(folder / "image.png"), img[:, :, ::-1])
    cv2.imwrite(str(folder / "labels.png"), lab)
    (folder / "costs.yaml").write_text("1: 0.0  # ground\n2: 1.0  # box\n")
    T = T_CAM_LIDAR @ T_bl  # T_CAM_LIDAR is the camera relative to the scene's base frame
    T = invert(T) if inverted else T
    write_calib_yaml(folder / "calib.yaml", FrameCalib(cam, T, T_bl, LIDAR_HEIGHT if T_base_lidar is None else None))
    (folder / "config.yaml").write_text(
        "mapper: {backend: projected}\nlidar_esdf: {size_x: 20.0, size_y: 20.0}\nfusion: {window_size: 16.0}\n"
    )
    return {k: folder / f for k, f in (("points", "points.npy"), ("image", "image.png"), ("labels", "labels.png"),
                                        ("costs", "costs.yaml"), ("calib", "calib.yaml"), ("config", "config.yaml"))}


def frame_args(files: dict[str, Path], out: Path, *extra: str) -> list[str]:
    return ["--points", str(files["points"]), "--image", str(files["image"]), "--calib", str(files["calib"]),
            "--labels", str(files["labels"]), "--label-costs", str(files["costs"]), "--config", str(files["config"]),
            "--out", str(out), *extra]
