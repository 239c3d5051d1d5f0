"""The rclpy side of the odometry tf buffer: subscribes to odometry, adds the robot's static frames."""

from __future__ import annotations

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.node import Node

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.geometry import transform_from_odometry
from splatblox_ros.convert.time import stamp_to_ns
from splatblox_ros.core.robot import RobotConfig
from splatblox_ros.core.tf import OdometryTfBuffer
from splatblox_ros.ros.log import Throttled
from splatblox_ros.ros.params import ParameterError
from splatblox_ros.ros.qos import ODOMETRY_QOS

POSE_FRAMES = ("base", "lidar")


class RosTfBuffer:
    """Odometry + static extrinsics as an :class:`OdometryTfBuffer`.

    Parameters (declared on ``node``):
        odometry_topic: LIO-SAM's odometry (default ``/lio_sam/mapping/odometry``, BEST_EFFORT).
        odometry_pose_frame: ``base`` or ``lidar``: whose pose the odometry reports (LIO-SAM reports
            the LiDAR's, under a hard-coded child frame name, so the name is not trusted).
        tf_window_s: odometry history kept [s] (0.5..600).
        tf_tolerance_s: how far a lookup may reach past the newest sample [s] (0..1).
    """

    def __init__(self, node: Node, robot: RobotConfig, odometry_topic: str = "/lio_sam/mapping/odometry") -> None:
        topic = node.declare_parameter("odometry_topic", odometry_topic).value
        pose_frame = node.declare_parameter("odometry_pose_frame", "base").value
        window_s = float(node.declare_parameter("tf_window_s", 10.0).value)
        tol_s = float(node.declare_parameter("tf_tolerance_s", 0.06).value)
        if pose_frame not in POSE_FRAMES:
            raise ParameterError(f"parameter 'odometry_pose_frame' must be one of {POSE_FRAMES}, got '{pose_frame}'")
        if not 0.5 <= window_s <= 600:
            raise ParameterError(f"parameter 'tf_window_s' must be in [0.5, 600] s, got {window_s}")
        if not 0 <= tol_s <= 1:
            raise ParameterError(f"parameter 'tf_tolerance_s' must be in [0, 1] s, got {tol_s}")
        self.robot = robot
        self.fixed_frame = "odom"
        self.base_frame = robot.frame("base")
        self.lidar_frame = robot.frame("lidar")
        self.camera_frame = robot.frame("camera")
        child = self.base_frame if pose_frame == "base" else self.lidar_frame
        self.buffer = OdometryTfBuffer(self.fixed_frame, child, int(window_s * 1e9), int(tol_s * 1e9))
        self.buffer.add_static(self.base_frame, self.lidar_frame, robot.T_base_lidar)
        self.buffer.add_static(self.base_frame, self.camera_frame, robot.T_base_camera)
        alias = robot.frames.get("lidar_alias")
        if alias:
            self.buffer.add_alias(alias, self.lidar_frame)
        self._node = node
        self._log = Throttled(node.get_logger())
        self._listeners: list = []
        self.sub = node.create_subscription(Odometry, topic, self._on_odometry, ODOMETRY_QOS)

    def _on_odometry(self, msg: Odometry) -> None:
        try:
            T = transform_from_odometry(msg)
        except ConversionError as exc:
            self._log.warn("bad_odometry", f"dropping odometry: {exc}")
            return
        if not self.buffer.add_odometry(stamp_to_ns(msg.header.stamp), T):
            self._node.get_logger().warning("odometry jumped back in time (bag loop?): tf buffer cleared")
        for fn in self._listeners:
            fn()

    def add_listener(self, fn) -> None:
        """Call ``fn()`` after every odometry sample (to retry work that waited for a pose)."""
        self._listeners.append(fn)

    def is_ahead(self, stamp_ns: int) -> bool:
        """True when ``stamp_ns`` is newer than the newest odometry: the pose may still arrive."""
        latest = self.buffer.latest_stamp_ns
        return latest is None or stamp_ns > latest + self.buffer.tolerance_ns

    def add_odometry(self, stamp_ns: int, T: np.ndarray) -> bool:
        return self.buffer.add_odometry(stamp_ns, T)

    def lookup(self, target: str, source: str, stamp_ns: int) -> np.ndarray:
        return self.buffer.lookup(target, source, stamp_ns)
