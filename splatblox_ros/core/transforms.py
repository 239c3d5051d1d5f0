"""SE(3) helpers on 4x4 homogeneous matrices and unit quaternions.

Conventions: quaternions are ``[x, y, z, w]`` (ROS order), transforms are ``T_<to>_<from>`` and
compose left to right (``T_odom_cam = T_odom_base @ T_base_cam``). Angles in radians.
"""

from __future__ import annotations

import numpy as np


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrices from quaternions. ``q``: [..., 4] xyzw (normalised here) -> [..., 3, 3]."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ValueError("quaternion of zero norm")
    x, y, z, w = np.moveaxis(q / n, -1, 0)
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion xyzw (w >= 0) from a rotation matrix [3, 3] (Shepperd's method)."""
    r = np.asarray(r, dtype=np.float64)
    tr = np.trace(r)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        q = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif r[1, 1] > r[2, 2]:
        s = np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        q = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return q if q[3] >= 0 else -q


def make_transform(rotation: np.ndarray | None = None, translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4 transform from a [3, 3] rotation (identity if None) and a translation [3] in metres."""
    t = np.eye(4)
    if rotation is not None:
        t[:3, :3] = rotation
    t[:3, 3] = translation
    return t


def transform_from_quat(q_xyzw, translation) -> np.ndarray:
    """4x4 transform from a quaternion xyzw and a translation [3]."""
    return make_transform(quat_to_rot(q_xyzw), translation)


def invert(t: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform (exact, using the transpose of the rotation)."""
    r = t[:3, :3]
    out = np.eye(4)
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ t[:3, 3]
    return out


def apply(t: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to points [N, 3]; returns [N, 3] in the dtype of ``points``."""
    pts = np.asarray(points)
    out = pts @ t[:3, :3].T.astype(pts.dtype, copy=False) + t[:3, 3].astype(pts.dtype, copy=False)
    return out


def rot_z(yaw: float) -> np.ndarray:
    """Rotation [3, 3] about +z by ``yaw`` radians."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_of(t: np.ndarray) -> float:
    """Heading (rotation about z) of a 4x4 transform, radians in (-pi, pi]."""
    return float(np.arctan2(t[1, 0], t[0, 0]))


def pose2d(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    """4x4 transform of a planar pose."""
    return make_transform(rot_z(yaw), (x, y, z))


def slerp(q0: np.ndarray, q1: np.ndarray, a: float) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions xyzw, ``a`` in [0, 1]."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    d = float(np.dot(q0, q1))
    if d < 0.0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + a * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(theta)
    return (np.sin((1 - a) * theta) * q0 + np.sin(a * theta) * q1) / s


def interpolate(t0: np.ndarray, t1: np.ndarray, a: float) -> np.ndarray:
    """Interpolate two transforms: linear in position, SLERP in rotation, ``a`` in [0, 1]."""
    q = slerp(rot_to_quat(t0[:3, :3]), rot_to_quat(t1[:3, :3]), a)
    return transform_from_quat(q, (1 - a) * t0[:3, 3] + a * t1[:3, 3])
