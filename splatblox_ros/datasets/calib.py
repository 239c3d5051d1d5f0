"""Camera + LiDAR calibration of one frame: a KITTI calib file or the package's calibration YAML.

The YAML (all lengths in metres)::

    camera: {width: 1920, height: 1200, K: [fx, 0, cx, 0, fy, cy, 0, 0, 1],
             distortion_model: plumb_bob, D: [k1, k2, p1, p2, k3]}
    T_cam_lidar: [16 numbers, row-major 4x4]   # maps LiDAR points into the camera optical frame
    T_base_lidar: [16 numbers]                  # optional, robot base (x forward, z up) <- LiDAR
    lidar_height: 1.0                           # optional [m], LiDAR origin above the ground

A KITTI object calib (``P2``, ``R0_rect``, ``Tr_velo_to_cam``) or odometry calib (``P2`` and
``Tr``) describes the rectified left colour camera; it has no image size, so the size comes from
the image it is used with. KITTI's Velodyne is x forward, z up, so ``T_base_lidar`` is identity.

Errors are :class:`CalibrationError` (a ``ValueError``) naming the file and the key.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from splatblox_ros.core.camera import DISTORTION_MODELS, CameraModel, camera_from_projection
from splatblox_ros.datasets.kitti import read_calib

#: Height of KITTI's Velodyne above the road [m] (the KITTI setup: HDL-64E roof mount).
KITTI_LIDAR_HEIGHT = 1.73


class CalibrationError(ValueError):
    """A calibration file that cannot be used."""


@dataclass(frozen=True)
class FrameCalib:
    """Everything needed to put one LiDAR scan into one image.

    Attributes:
        camera: intrinsics (and distortion) at the image's resolution.
        T_cam_lidar: [4, 4] float64, LiDAR frame -> camera optical frame (x right, y down, z forward).
        T_base_lidar: [4, 4] float64, LiDAR frame -> robot base (x forward, z up); identity if absent.
        lidar_height: LiDAR origin above the ground [m], None if unknown.
        source: what it was read from (for messages).
    """

    camera: CameraModel
    T_cam_lidar: np.ndarray
    T_base_lidar: np.ndarray
    lidar_height: float | None = None
    source: str = ""

    @property
    def T_base_cam(self) -> np.ndarray:
        """[4, 4] camera optical frame -> robot base."""
        return self.T_base_lidar @ np.linalg.inv(self.T_cam_lidar)


def check_rigid(T: np.ndarray, name: str, where: str = "", tol: float = 1e-3) -> np.ndarray:
    """``T`` as a [4, 4] float64 rigid transform; CalibrationError naming ``name`` otherwise."""
    pre = f"{where}: " if where else ""
    M = np.asarray(T, dtype=np.float64)
    if M.size != 16:
        raise CalibrationError(f"{pre}{name} must hold 16 numbers (row-major 4x4), got {M.size}")
    M = M.reshape(4, 4)
    if not np.isfinite(M).all():
        raise CalibrationError(f"{pre}{name} holds non-finite numbers")
    R = M[:3, :3]
    if not np.allclose(M[3], [0, 0, 0, 1], atol=1e-9):
        raise CalibrationError(f"{pre}{name} must end with the row [0, 0, 0, 1], got {M[3].tolist()}")
    if np.abs(R @ R.T - np.eye(3)).max() > tol or np.linalg.det(R) < 0:
        raise CalibrationError(f"{pre}{name}: the upper-left 3x3 block is not a rotation (orthonormal, det +1)")
    return M


def _numbers(d: dict, key: str, where: str, size: int | None = None) -> np.ndarray:
    if key not in d:
        raise CalibrationError(f"{where}: missing '{key}'")
    try:
        a = np.asarray(d[key], dtype=np.float64).ravel()
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{where}: '{key}' must be a list of numbers ({exc})") from exc
    if size is not None and a.size != size:
        raise CalibrationError(f"{where}: '{key}' must hold {size} numbers, got {a.size}")
    return a


def read_calib_yaml(path: str | Path) -> FrameCalib:
    """Read the calibration YAML described in the module docstring."""
    path = Path(path)
    try:
        d = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise CalibrationError(f"{path}: not valid YAML ({exc})") from exc
    if not isinstance(d, dict):
        raise CalibrationError(f"{path}: expected a mapping with 'camera' and 'T_cam_lidar'")
    cam_d = d.get("camera")
    if not isinstance(cam_d, dict):
        raise CalibrationError(f"{path}: missing 'camera' mapping (width, height, K, distortion_model, D)")
    where = f"{path} camera"
    for key in ("width", "height"):
        if not isinstance(cam_d.get(key), int) or cam_d[key] <= 0:
            raise CalibrationError(f"{where}: '{key}' must be a positive integer [px], got {cam_d.get(key)!r}")
    K = _numbers(cam_d, "K", where, 9)
    model = str(cam_d.get("distortion_model", "plumb_bob"))
    if model not in DISTORTION_MODELS:
        raise CalibrationError(f"{where}: distortion_model '{model}' not one of {DISTORTION_MODELS}")
    D = _numbers(cam_d, "D", where) if "D" in cam_d else np.zeros(5)
    try:
        cam = CameraModel(int(cam_d["width"]), int(cam_d["height"]), K.reshape(3, 3), D, model)
    except ValueError as exc:
        raise CalibrationError(f"{where}: {exc}") from exc
    T_cam_lidar = check_rigid(_numbers(d, "T_cam_lidar", str(path), 16), "T_cam_lidar", str(path))
    T_base_lidar = (
        check_rigid(_numbers(d, "T_base_lidar", str(path), 16), "T_base_lidar", str(path)) if "T_base_lidar" in d else np.eye(4)
    )
    h = d.get("lidar_height")
    if h is not None and not (isinstance(h, (int, float)) and np.isfinite(h) and 0.0 <= h <= 20.0):
        raise CalibrationError(f"{path}: lidar_height must be in [0, 20] m, got {h!r}")
    return FrameCalib(cam, T_cam_lidar, T_base_lidar, None if h is None else float(h), str(path))


def write_calib_yaml(path: str | Path, calib: FrameCalib) -> Path:
    """Write ``calib`` in the YAML format :func:`read_calib_yaml` reads."""
    cam = calib.camera
    d = {
        "camera": {
            "width": int(cam.width), "height": int(cam.height), "K": [float(v) for v in cam.K.ravel()],
            "distortion_model": cam.distortion_model, "D": [float(v) for v in cam.D],
        },
        "T_cam_lidar": [float(v) for v in np.asarray(calib.T_cam_lidar).ravel()],
        "T_base_lidar": [float(v) for v in np.asarray(calib.T_base_lidar).ravel()],
    }
    if calib.lidar_height is not None:
        d["lidar_height"] = float(calib.lidar_height)
    path = Path(path)
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path


def kitti_frame_calib(calib: dict[str, np.ndarray], width: int, height: int, source: str = "") -> FrameCalib:
    """Camera 2 of a KITTI object (``R0_rect``, ``Tr_velo_to_cam``) or odometry (``Tr``) calib."""
    if "P2" not in calib:
        raise CalibrationError(f"{source}: KITTI calib lacks 'P2' (keys: {sorted(calib)})")
    if calib["P2"].size != 12:
        raise CalibrationError(f"{source}: KITTI 'P2' must hold 12 numbers, got {calib['P2'].size}")
    tr_key = "Tr_velo_to_cam" if "Tr_velo_to_cam" in calib else "Tr" if "Tr" in calib else None
    if tr_key is None:
        raise CalibrationError(f"{source}: KITTI calib lacks 'Tr_velo_to_cam' (object) or 'Tr' (odometry)")
    if calib[tr_key].size != 12:
        raise CalibrationError(f"{source}: KITTI '{tr_key}' must hold 12 numbers, got {calib[tr_key].size}")
    R0 = np.eye(4)
    if "R0_rect" in calib:
        if calib["R0_rect"].size != 9:
            raise CalibrationError(f"{source}: KITTI 'R0_rect' must hold 9 numbers, got {calib['R0_rect'].size}")
        R0[:3, :3] = calib["R0_rect"].reshape(3, 3)
    Tr = np.eye(4)
    Tr[:3, :] = calib[tr_key].reshape(3, 4)
    cam, T_cam_rect = camera_from_projection(calib["P2"].reshape(3, 4), int(width), int(height))
    T = T_cam_rect @ R0 @ Tr
    # R0_rect is a rotation only to ~1e-4: re-orthonormalise so downstream inverses stay rigid.
    U, _, Vt = np.linalg.svd(T[:3, :3])
    T[:3, :3] = U @ Vt
    return FrameCalib(cam, T, np.eye(4), KITTI_LIDAR_HEIGHT, source)


def is_calib_yaml(path: str | Path) -> bool:
    return Path(path).suffix.lower() in (".yaml", ".yml")


def read_frame_calib(path: str | Path, image_size: tuple[int, int] | None = None) -> FrameCalib:
    """A KITTI calib (``.txt``) or calibration YAML (``.yaml``/``.yml``).

    Args:
        path: the file.
        image_size: (width, height) [px] of the image it is used with; required for a KITTI calib
            (which has no size) and checked against the YAML's camera size.
    Raises:
        FileNotFoundError, CalibrationError (including a size mismatch between image and calibration).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"calibration file not found: {path}")
    if is_calib_yaml(path):
        calib = read_calib_yaml(path)
        if image_size is not None and (calib.camera.width, calib.camera.height) != tuple(image_size):
            raise CalibrationError(
                f"{path}: calibration is for a {calib.camera.width}x{calib.camera.height} image but the image is "
                f"{image_size[0]}x{image_size[1]} (mismatched image and calibration size)"
            )
        return calib
    try:
        raw = read_calib(path)
    except (ValueError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: not a KITTI calib file nor a calibration YAML ({exc})") from exc
    if not raw:
        raise CalibrationError(f"{path}: no 'KEY: numbers' lines; expected a KITTI calib file or a .yaml calibration")
    if image_size is None:
        raise CalibrationError(f"{path}: a KITTI calib needs the image size")
    calib = kitti_frame_calib(raw, image_size[0], image_size[1], str(path))
    cx, cy = calib.camera.cx, calib.camera.cy
    if not (0 <= cx < image_size[0] and 0 <= cy < image_size[1]):
        raise CalibrationError(
            f"{path}: principal point ({cx:.1f}, {cy:.1f}) lies outside the {image_size[0]}x{image_size[1]} image "
            "(mismatched image and calibration size?)"
        )
    return calib
