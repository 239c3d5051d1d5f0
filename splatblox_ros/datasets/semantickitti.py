"""SemanticKITTI / KITTI odometry sequences: scans, per-point labels, poses, times, calibration.

A sequence folder holds ``velodyne/NNNNNN.bin``, optionally ``labels/NNNNNN.label`` (uint32 per
point: low 16 bits the semantic class, high 16 bits the instance), ``poses.txt`` (left camera
poses ``T_world_cam0``, one 3x4 row-major matrix per line, indexed by scan number), ``times.txt``
(seconds) and ``calib.txt`` (``Tr``: Velodyne -> camera 0). LiDAR poses are
``T_world_velo(i) = inv(Tr) @ P(i) @ Tr``. Frames: Velodyne x forward, y left, z up, metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from splatblox_ros.datasets.kitti import odometry_lidar_poses, read_calib, read_poses
from splatblox_ros.datasets.pointfiles import PointFile, PointFileError, numbered_scans, read_bin

#: SemanticKITTI classes on which a robot can drive (road, parking, sidewalk, other-ground,
#: lane-marking, terrain).
GROUND_CLASSES = (40, 44, 48, 49, 60, 72)
#: Rigid obstacles: car, bicycle, motorcycle, truck, other-vehicle, person, bicyclist,
#: motorcyclist, building, fence, other-structure, trunk, pole, traffic-sign (+ moving variants).
OBSTACLE_CLASSES = (10, 11, 15, 18, 20, 30, 31, 32, 50, 51, 52, 71, 80, 81, 252, 253, 254, 255, 256, 257, 258, 259)


def read_label(path: str | Path, n_points: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(semantic class [N] uint16, instance [N] uint16) of a SemanticKITTI ``.label`` file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"label file not found: {path}")
    raw = np.fromfile(path, dtype="<u4")
    if path.stat().st_size % 4:
        raise PointFileError(f"{path}: {path.stat().st_size} bytes is not a whole number of uint32 labels")
    if n_points is not None and raw.size != n_points:
        raise PointFileError(f"{path}: {raw.size} labels for a scan of {n_points} points")
    return (raw & 0xFFFF).astype(np.uint16), (raw >> 16).astype(np.uint16)


class LabelledScans:
    """Scan access shared by the SemanticKITTI-layout sequences: ``scan_files`` (one ``.bin`` per
    scan) with a ``.label`` of the same stem in the folder ``LABEL_DIR`` under ``root``."""

    LABEL_DIR = "labels"
    root: Path
    scan_files: list[Path]

    def __len__(self) -> int:
        return len(self.scan_files)

    def scan(self, i: int) -> PointFile:
        """The i-th scan (by position) with its ``intensity``; no points are dropped (labels align)."""
        return read_bin(self.scan_files[i])

    def label_file(self, i: int) -> Path:
        return self.root / self.LABEL_DIR / f"{self.scan_files[i].stem}.label"

    def has_labels(self, i: int) -> bool:
        return self.label_file(i).is_file()

    def labels(self, i: int, n_points: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(class, instance) [N] uint16 of the i-th scan."""
        return read_label(self.label_file(i), n_points)


@dataclass
class SemanticKittiSequence(LabelledScans):
    """One sequence folder (see the module docstring).

    Attributes:
        root: the folder.
        scan_files: ``velodyne/*.bin`` in scan order.
        scan_ids: [S] int, the scan numbers (file stems).
        lidar_poses: [S, 4, 4] float64 ``T_world_velo`` of each scan (None without poses.txt).
        times_s: [S] float64 scan times [s] (None without times.txt).
    """

    root: Path
    scan_files: list[Path]
    scan_ids: np.ndarray
    lidar_poses: np.ndarray | None
    times_s: np.ndarray | None
    Tr: np.ndarray

    @classmethod
    def open(cls, root: str | Path) -> SemanticKittiSequence:
        """Read a sequence folder; FileNotFoundError / PointFileError name what is missing or wrong."""
        root = Path(root)
        files, ids = numbered_scans(root / "velodyne", "a SemanticKITTI sequence folder")
        Tr = np.eye(4)
        calib_path = root / "calib.txt"
        if calib_path.is_file():
            c = read_calib(calib_path)
            if "Tr" not in c or c["Tr"].size != 12:
                raise PointFileError(f"{calib_path}: no 12-number 'Tr' line (Velodyne -> camera 0)")
            Tr[:3, :] = c["Tr"].reshape(3, 4)
        poses = None
        if (root / "poses.txt").is_file():
            cam_poses = read_poses(root / "poses.txt")
            if ids.max() >= len(cam_poses):
                raise PointFileError(f"{root / 'poses.txt'}: {len(cam_poses)} poses, but scan {ids.max()} exists")
            if not calib_path.is_file():
                raise FileNotFoundError(f"{root}: poses.txt needs calib.txt (its 'Tr' maps camera-0 poses to the LiDAR)")
            poses = odometry_lidar_poses(cam_poses[ids], Tr)
        times = None
        if (root / "times.txt").is_file():
            t = np.loadtxt(root / "times.txt", dtype=np.float64).reshape(-1)
            if ids.max() >= len(t):
                raise PointFileError(f"{root / 'times.txt'}: {len(t)} times, but scan {ids.max()} exists")
            times = t[ids]
        return cls(root, files, ids, poses, times, Tr)

