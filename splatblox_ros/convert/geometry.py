"""Pose, Odometry, TransformStamped, PoseStamped <-> 4x4 transforms."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Pose, PoseStamped, TransformStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import Header

from splatblox_ros.convert import ConversionError
from splatblox_ros.core.transforms import rot_to_quat, transform_from_quat


def _quat(q, what: str) -> np.ndarray:
    v = np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
    n = np.linalg.norm(v)
    if not np.isfinite(v).all() or abs(n - 1.0) > 1e-2:
        raise ConversionError(f"{what}.orientation is not a unit quaternion ({v.tolist()}, norm {n:.4f})")
    return v / n


def transform_from_pose(pose: Pose, what: str = "pose") -> np.ndarray:
    """4x4 ``T_frame_child`` of a geometry_msgs/Pose."""
    t = np.array([pose.position.x, pose.position.y, pose.position.z])
    if not np.isfinite(t).all():
        raise ConversionError(f"{what}.position is not finite ({t.tolist()})")
    return transform_from_quat(_quat(pose.orientation, what), t)


def pose_from_transform(T: np.ndarray) -> Pose:
    p = Pose()
    p.position.x, p.position.y, p.position.z = (float(v) for v in T[:3, 3])
    q = rot_to_quat(T[:3, :3])
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = (float(v) for v in q)
    return p


def transform_from_odometry(msg: Odometry) -> np.ndarray:
    """``T_<header.frame_id>_<child_frame_id>`` of an Odometry message."""
    return transform_from_pose(msg.pose.pose, "odometry.pose.pose")


def odometry_from_transform(T: np.ndarray, header: Header, child_frame_id: str, twist=(0.0,) * 6) -> Odometry:
    """Odometry with pose ``T`` and twist (vx, vy, vz, wx, wy, wz) in the child frame."""
    msg = Odometry()
    msg.header = header
    msg.child_frame_id = child_frame_id
    msg.pose.pose = pose_from_transform(T)
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = (float(v) for v in twist)
    return msg


def transform_from_transform_stamped(msg: TransformStamped) -> np.ndarray:
    tr = msg.transform
    t = np.array([tr.translation.x, tr.translation.y, tr.translation.z])
    return transform_from_quat(_quat(tr.rotation, "transform"), t)


def transform_stamped_from_transform(T: np.ndarray, header: Header, child_frame_id: str) -> TransformStamped:
    msg = TransformStamped()
    msg.header = header
    msg.child_frame_id = child_frame_id
    msg.transform.translation.x, msg.transform.translation.y, msg.transform.translation.z = (float(v) for v in T[:3, 3])
    q = rot_to_quat(T[:3, :3])
    r = msg.transform.rotation
    r.x, r.y, r.z, r.w = (float(v) for v in q)
    return msg


def pose_stamped(T: np.ndarray, header: Header) -> PoseStamped:
    msg = PoseStamped()
    msg.header = header
    msg.pose = pose_from_transform(T)
    return msg


def twist_from_odometry(msg: Odometry) -> np.ndarray:
    """(vx, vy, vz, wx, wy, wz) of an Odometry, in its child frame."""
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    return np.array([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z])
