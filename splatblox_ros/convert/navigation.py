"""Messages of the MPPI follower: goals (PoseStamped), waypoints and plans (Path), velocity commands
(Twist / TwistStamped), candidate rollouts (MarkerArray). Added by the follower's area; the only
place where these message fields are touched for it.
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point, PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry, Path
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.geometry import pose_from_transform, transform_from_pose, twist_from_odometry
from splatblox_ros.convert.time import stamp_to_ns
from splatblox_ros.core.transforms import pose2d


def goal_from_pose_stamped(msg: PoseStamped) -> tuple[str, int, np.ndarray]:
    """(frame_id, stamp_ns, T_frame_goal 4x4) of a goal; raises ConversionError when malformed."""
    return msg.header.frame_id, stamp_to_ns(msg.header.stamp), transform_from_pose(msg.pose, "goal_pose.pose")


def poses_from_path(msg: Path) -> tuple[str, list[np.ndarray]]:
    """(frame_id, [T_frame_pose 4x4]) of a Path; a pose's own header frame must match the path's
    (or be empty)."""
    frame = msg.header.frame_id
    out = []
    for i, ps in enumerate(msg.poses):  # waypoints: a handful
        if ps.header.frame_id and frame and ps.header.frame_id != frame:
            raise ConversionError(f"waypoints.poses[{i}].header.frame_id '{ps.header.frame_id}' differs from the path's '{frame}'")
        out.append(transform_from_pose(ps.pose, f"waypoints.poses[{i}].pose"))
    if not out:
        raise ConversionError("waypoints Path has no poses")
    return frame or (msg.poses[0].header.frame_id if msg.poses else ""), out


def path_msg(xy_yaw: np.ndarray, header: Header) -> Path:
    """nav_msgs/Path from points [N, 2] (x, y; heading along the path) or poses [N, 3] (x, y, yaw)."""
    pts = np.asarray(xy_yaw, np.float64)
    if pts.shape[1] == 2:
        d = np.diff(pts, axis=0) if len(pts) > 1 else np.zeros((1, 2))
        d = np.vstack([d, d[-1:]])[: len(pts)]
        yaw = np.arctan2(d[:, 1], d[:, 0])
    else:
        yaw = pts[:, 2]
    msg = Path()
    msg.header = header
    for x, y, a in zip(pts[:, 0], pts[:, 1], yaw):  # one PoseStamped object per path point (no bulk API)
        ps = PoseStamped()
        ps.header = header
        ps.pose = pose_from_transform(pose2d(float(x), float(y), float(a)))
        msg.poses.append(ps)
    return msg


def twist_msg(cmd, header: Header | None = None) -> Twist | TwistStamped:
    """Twist from (vx, vy, wz); TwistStamped when a header is given."""
    t = Twist()
    t.linear.x, t.linear.y, t.angular.z = (float(v) for v in cmd)
    if header is None:
        return t
    ts = TwistStamped()
    ts.header = header
    ts.twist = t
    return ts


def cmd_from_twist(msg: Twist | TwistStamped) -> tuple[float, float, float]:
    """(vx, vy, wz) of a Twist or TwistStamped (the inverse of :func:`twist_msg`); non-finite raises."""
    t = msg.twist if isinstance(msg, TwistStamped) else msg
    cmd = (float(t.linear.x), float(t.linear.y), float(t.angular.z))
    if not all(np.isfinite(cmd)):
        raise ConversionError(f"cmd_vel has non-finite components {cmd}")
    return cmd


def twist_from_odometry_msg(msg: Odometry) -> np.ndarray:
    """(vx, vy, wz) body velocity of an Odometry (its child frame); non-finite raises."""
    v = twist_from_odometry(msg)[[0, 1, 5]]
    if not np.isfinite(v).all():
        raise ConversionError(f"odometry.twist is not finite ({v.tolist()})")
    return v


def rollout_markers(rollouts: np.ndarray, header: Header, ns: str = "mppi_rollouts", stride: int = 4) -> MarkerArray:
    """One LINE_LIST marker drawing candidate rollouts [K, T, 2] (every ``stride``-th step)."""
    r = np.asarray(rollouts, np.float64)[:, ::stride]
    seg = np.stack([r[:, :-1], r[:, 1:]], axis=2).reshape(-1, 2)  # [K*(T'-1)*2, 2] segment ends
    m = Marker()
    m.header = header
    m.ns = ns
    m.id = 0
    m.type = Marker.LINE_LIST
    m.action = Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = 0.01
    m.color.r, m.color.g, m.color.b, m.color.a = 0.2, 0.6, 1.0, 0.5
    m.points = [Point(x=float(x), y=float(y), z=0.05) for x, y in seg]  # Marker has no bulk point API
    return MarkerArray(markers=[m])
