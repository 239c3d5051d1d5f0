"""KITTI object / odometry readers: Velodyne scans, calibration files, 3D box labels, poses.

KITTI frames: Velodyne x forward, y left, z up; the rectified camera frame x right, y down, z
forward. A LiDAR point projects as ``P2 @ R0_rect @ Tr_velo_to_cam @ [x y z 1]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from splatblox_ros.core.camera import CameraModel, camera_from_projection


def read_velodyne(path: str | Path) -> np.ndarray:
    """[N, 4] float32 (x, y, z, reflectance) of a KITTI ``.bin`` scan."""
    size = Path(path).stat().st_size  # np.fromfile would silently drop a partial trailing float
    if size % 16:
        raise ValueError(f"{path}: {size} bytes is not a whole number of 16-byte KITTI points")
    return np.fromfile(path, dtype="<f4").reshape(-1, 4)


def read_calib(path: str | Path) -> dict[str, np.ndarray]:
    """Every ``KEY: numbers`` line of a KITTI calib file as a flat float64 array."""
    out = {}
    for line in Path(path).read_text().splitlines():
        if ":" not in line:
            continue
        key, vals = line.split(":", 1)
        try:
            out[key.strip()] = np.array([float(v) for v in vals.split()])
        except ValueError as exc:
            raise ValueError(f"{path}: cannot parse line '{key}': {exc}") from exc
    return out


def _h(m: np.ndarray, rows: int) -> np.ndarray:
    T = np.eye(4)
    T[:rows, : m.size // rows] = m.reshape(rows, -1)
    return T


def object_camera(calib: dict[str, np.ndarray], width: int, height: int) -> tuple[CameraModel, np.ndarray]:
    """Camera 2 of a KITTI object calib and ``T_cam_velo`` (so pixels = camera.project(T_cam_velo @ p))."""
    for key in ("P2", "R0_rect", "Tr_velo_to_cam"):
        if key not in calib:
            raise ValueError(f"KITTI calib lacks '{key}'")
    cam, T_cam_rect = camera_from_projection(calib["P2"].reshape(3, 4), width, height)
    R0 = np.eye(4)
    R0[:3, :3] = calib["R0_rect"].reshape(3, 3)
    return cam, T_cam_rect @ R0 @ _h(calib["Tr_velo_to_cam"], 3)


@dataclass(frozen=True)
class ObjectLabel:
    """One line of a KITTI ``label_2`` file. Box in the rectified camera frame; ``location`` is the
    bottom centre, ``dims`` = (h, w, l) metres, ``ry`` rotation about the camera's y axis."""

    type: str
    truncated: float
    occluded: int
    alpha: float
    bbox: tuple[float, float, float, float]  # x1, y1, x2, y2 [px]
    dims: tuple[float, float, float]
    location: tuple[float, float, float]
    ry: float

    def points_inside(self, points_rect: np.ndarray, ground_margin: float = 0.0) -> np.ndarray:
        """Mask [N] of rectified-camera points [N, 3] inside the 3D box.

        ``ground_margin`` [m] leaves out the bottom slab of the box: the box stands on the ground,
        so returns there are the road under the object, not the object.
        """
        h, w, l = self.dims
        c, s = np.cos(self.ry), np.sin(self.ry)
        d = points_rect - np.asarray(self.location)
        # into the box frame: rotate by -ry about y
        x = c * d[:, 0] - s * d[:, 2]
        z = s * d[:, 0] + c * d[:, 2]
        y = d[:, 1]
        return (np.abs(x) <= l / 2) & (np.abs(z) <= w / 2) & (y <= -ground_margin) & (y >= -h)


def read_labels(path: str | Path) -> list[ObjectLabel]:
    out = []
    for line in Path(path).read_text().splitlines():
        f = line.split()
        if len(f) < 15:
            continue
        v = [float(x) for x in f[1:15]]
        out.append(ObjectLabel(f[0], v[0], int(v[1]), v[2], tuple(v[3:7]), tuple(v[7:10]), tuple(v[10:13]), v[13]))
    return out


def read_poses(path: str | Path) -> np.ndarray:
    """[M, 4, 4] poses from a KITTI odometry ``poses.txt`` (one 3x4 row-major matrix per line)."""
    m = np.loadtxt(path, dtype=np.float64).reshape(-1, 12)
    T = np.tile(np.eye(4), (m.shape[0], 1, 1))
    T[:, :3, :] = m.reshape(-1, 3, 4)
    return T


def odometry_lidar_poses(poses_cam0: np.ndarray, Tr: np.ndarray) -> np.ndarray:
    """LiDAR poses ``T_w_velo = inv(Tr) @ P @ Tr`` from camera-0 poses [M, 4, 4] and ``Tr`` (3x4 or 4x4)."""
    T = _h(np.asarray(Tr), 3) if np.asarray(Tr).size == 12 else np.asarray(Tr)
    return np.linalg.inv(T)[None] @ poses_cam0 @ T[None]
