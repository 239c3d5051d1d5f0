"""RELLIS-3D sequences (Jiang et al., 2021): Ouster OS1 scans, Basler (pylon) images, poses, labels.

A sequence folder (``Rellis-3D/00000``) holds:

- ``os1_cloud_node_kitti_bin/NNNNNN.bin``: Ouster OS1-64 scans, float32 (x, y, z, intensity);
- ``os1_cloud_node_semantickitti_label_id/NNNNNN.label`` (optional): uint32 labels per point;
- ``pylon_camera_node/frameNNNNNN-SSSSSSSSSS_MMM.jpg``: images named by frame number and stamp
  (seconds ``_`` milliseconds); ``pylon_camera_node_label_id/`` (optional) the label-id PNGs;
- ``poses.txt``: one 3x4 row-major pose per scan (SemanticKITTI format); with a ``calib.txt``
  holding ``Tr`` they are mapped to the LiDAR as ``inv(Tr) @ P @ Tr``, without it they are the
  LiDAR's own poses;
- ``transforms.yaml``: the camera extrinsic under ``os1_cloud_node-pylon_camera_node`` as
  ``q: {w, x, y, z}``, ``t: {x, y, z}``, stored camera-to-LiDAR (``T_lidar_cam``: it maps
  camera-frame points into the LiDAR frame), so ``T_cam_lidar`` is its inverse;
- ``camera_info.txt``: ``fx fy cx cy`` (optionally followed by the 5 plumb_bob coefficients).

``transforms.yaml`` and ``camera_info.txt`` are looked for in the sequence folder, then in its
parent. Without distortion coefficients in ``camera_info.txt`` the dataset's published pylon
camera coefficients (:data:`PYLON_DISTORTION`, from the RELLIS-3D projection example) are used.

Scan times: ``times.txt`` (seconds) if present, otherwise interpolated (linearly extrapolated at
the ends) over frame numbers from the image stamps (images and scans share frame numbers in the
released sequences).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from splatblox_ros.core.camera import CameraModel
from splatblox_ros.core.transforms import invert, transform_from_quat
from splatblox_ros.datasets.kitti import odometry_lidar_poses, read_calib, read_poses
from splatblox_ros.datasets.pointfiles import PointFileError, natural_key, numbered_scans
from splatblox_ros.datasets.semantickitti import LabelledScans

#: plumb_bob coefficients of RELLIS-3D's pylon camera (k1, k2, p1, p2, k3).
PYLON_DISTORTION = (-0.134313, -0.025905, 0.002181, 0.00084, 0.0)
EXTRINSIC_KEY = "os1_cloud_node-pylon_camera_node"
_IMAGE_NAME = re.compile(r"frame(\d+)-(\d+)_(\d+)$")


def parse_image_name(path: Path) -> tuple[int, int]:
    """(frame number, stamp [ns]) of ``frame000104-1581624663_149.jpg``."""
    m = _IMAGE_NAME.match(path.stem)
    if not m:
        raise PointFileError(f"{path}: image name is not frameNNNNNN-SECONDS_MILLIS")
    frac = m.group(3)
    return int(m.group(1)), int(m.group(2)) * 1_000_000_000 + int(frac) * 10 ** (9 - len(frac))


def read_extrinsic(path: str | Path, key: str = EXTRINSIC_KEY) -> np.ndarray:
    """``T_cam_lidar`` [4, 4] from a RELLIS-3D ``transforms.yaml`` (stored camera-to-LiDAR, inverted here)."""
    path = Path(path)
    d = yaml.safe_load(path.read_text())
    if not isinstance(d, dict) or key not in d:
        raise PointFileError(f"{path}: no '{key}' entry (keys: {sorted(d) if isinstance(d, dict) else d!r})")
    e = d[key]
    try:
        q = np.array([e["q"]["x"], e["q"]["y"], e["q"]["z"], e["q"]["w"]], dtype=np.float64)
        t = np.array([e["t"]["x"], e["t"]["y"], e["t"]["z"]], dtype=np.float64)
    except (KeyError, TypeError) as exc:
        raise PointFileError(f"{path}: '{key}' must hold q: {{w, x, y, z}} and t: {{x, y, z}} ({exc})") from exc
    return invert(transform_from_quat(q, t))


def read_camera_info(path: str | Path, width: int, height: int) -> CameraModel:
    """The pylon camera from ``camera_info.txt`` (``fx fy cx cy [k1 k2 p1 p2 k3]``) at ``width`` x ``height``."""
    path = Path(path)
    v = np.loadtxt(path, dtype=np.float64).reshape(-1)
    if v.size not in (4, 9):
        raise PointFileError(f"{path}: expected 'fx fy cx cy' (+ 5 distortion coefficients), got {v.size} numbers")
    K = np.array([[v[0], 0.0, v[2]], [0.0, v[1], v[3]], [0.0, 0.0, 1.0]])
    D = v[4:9] if v.size == 9 else np.asarray(PYLON_DISTORTION)
    return CameraModel(int(width), int(height), K, D, "plumb_bob")


def _find(root: Path, name: str) -> Path | None:
    for p in (root / name, root.parent / name):
        if p.is_file():
            return p
    return None


@dataclass
class Rellis3dSequence(LabelledScans):
    """One RELLIS-3D sequence folder (see the module docstring).

    Attributes:
        scan_files: scans in order; scan_ids: [S] their frame numbers.
        image_files: images in order; image_ids: [I] frame numbers; image_stamps_ns: [I] int64.
        scan_stamps_ns: [S] int64.
        lidar_poses: [S, 4, 4] ``T_world_lidar`` (None without poses.txt).
        T_cam_lidar: [4, 4] LiDAR -> camera optical frame (None without transforms.yaml).
        camera_info: the camera_info.txt path (None if absent).
    """

    LABEL_DIR = "os1_cloud_node_semantickitti_label_id"
    root: Path
    scan_files: list[Path]
    scan_ids: np.ndarray
    scan_stamps_ns: np.ndarray
    image_files: list[Path]
    image_ids: np.ndarray
    image_stamps_ns: np.ndarray
    lidar_poses: np.ndarray | None
    T_cam_lidar: np.ndarray | None
    camera_info: Path | None

    @classmethod
    def open(cls, root: str | Path) -> Rellis3dSequence:
        root = Path(root)
        scans, scan_ids = numbered_scans(root / "os1_cloud_node_kitti_bin", "a RELLIS-3D sequence folder")
        img_dir = root / "pylon_camera_node"
        images = sorted([*img_dir.glob("frame*.jpg"), *img_dir.glob("frame*.png")], key=natural_key) if img_dir.is_dir() else []
        parsed = [parse_image_name(p) for p in images]
        image_ids = np.array([p[0] for p in parsed], dtype=np.int64)
        image_stamps = np.array([p[1] for p in parsed], dtype=np.int64)
        times_path = root / "times.txt"
        if times_path.is_file():
            t = np.loadtxt(times_path, dtype=np.float64).reshape(-1)
            if scan_ids.max() >= len(t):
                raise PointFileError(f"{times_path}: {len(t)} times, but scan {scan_ids.max()} exists")
            scan_stamps = np.rint(t[scan_ids] * 1e9).astype(np.int64)
        elif len(image_ids) >= 2:
            rel = (image_stamps - image_stamps[0]).astype(np.float64)  # relative: float64 keeps the nanoseconds
            t = np.interp(scan_ids, image_ids, rel)
            period = (rel[-1] - rel[0]) / max(image_ids[-1] - image_ids[0], 1)  # ns per frame number
            t = np.where(scan_ids < image_ids[0], rel[0] + (scan_ids - image_ids[0]) * period, t)
            t = np.where(scan_ids > image_ids[-1], rel[-1] + (scan_ids - image_ids[-1]) * period, t)
            scan_stamps = image_stamps[0] + np.rint(t).astype(np.int64)
        else:
            raise FileNotFoundError(f"{root}: no times.txt and fewer than two stamped images: scan times unknown")
        if np.any(np.diff(scan_stamps) <= 0):
            raise PointFileError(f"{root}: scan times do not increase (times.txt or image names)")
        poses = None
        if (root / "poses.txt").is_file():
            p = read_poses(root / "poses.txt")
            if scan_ids.max() >= len(p):
                raise PointFileError(f"{root / 'poses.txt'}: {len(p)} poses, but scan {scan_ids.max()} exists")
            p = p[scan_ids]
            calib = root / "calib.txt"
            if calib.is_file():
                c = read_calib(calib)
                if "Tr" in c and c["Tr"].size == 12:
                    p = odometry_lidar_poses(p, c["Tr"])
            poses = p
        ext = _find(root, "transforms.yaml")
        return cls(
            root, scans, scan_ids, scan_stamps, images, image_ids, image_stamps, poses,
            read_extrinsic(ext) if ext else None, _find(root, "camera_info.txt"),
        )

    def camera(self, width: int, height: int) -> CameraModel:
        if self.camera_info is None:
            raise FileNotFoundError(f"{self.root}: no camera_info.txt (here or in the parent folder)")
        return read_camera_info(self.camera_info, width, height)
