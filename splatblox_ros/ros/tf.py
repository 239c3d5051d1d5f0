"""The rclpy side of the odometry tf buffer: subscribes to odometry, adds the robot's static frames.

It is also where a node learns that time went backwards, whichever way it shows: the odometry
starts a new timeline (``core.tf``'s run rule: a looped bag, a restarted LIO-SAM) or the node's
ROS clock jumps back by more than ``clock_jump_s`` (``/clock`` of a looped bag or a restarted
simulator). Either clears the buffer and calls every ``add_reset_listener`` callback, so each node
drops its time-keyed state (sync buffers, pending work, maps from the old timeline) at the same
moment. Bad odometry (non-finite, non-unit quaternion) and out-of-order samples are counted, and
odometry silent for ``odometry_timeout_s`` (wall time) is reported; :meth:`diagnostics` gives all
of it to the node's ``/diagnostics``.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.clock import ClockChange, JumpThreshold, TimeJump
from rclpy.duration import Duration
from rclpy.node import Node

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.geometry import transform_from_odometry
from splatblox_ros.convert.time import stamp_to_ns
from splatblox_ros.core.checks import check_choice, check_range
from splatblox_ros.core.robot import RobotConfig
from splatblox_ros.core.tf import RESET, OdometryTfBuffer
from splatblox_ros.ros.log import Throttled
from splatblox_ros.ros.params import declare_config
from splatblox_ros.ros.qos import ODOMETRY_QOS

POSE_FRAMES = ("base", "lidar")


@dataclass(frozen=True)
class OdometryParams:
    """The odometry parameters every node's :class:`RosTfBuffer` declares (see there)."""

    odometry_topic: str = "/lio_sam/mapping/odometry"
    odometry_pose_frame: str = "base"
    tf_window_s: float = 10.0
    tf_tolerance_s: float = 0.06
    odometry_timeout_s: float = 1.0

    def __post_init__(self) -> None:
        check_choice("odometry_pose_frame", self.odometry_pose_frame, POSE_FRAMES)
        check_range("tf_window_s", self.tf_window_s, 0.5, 600.0, unit="s")
        check_range("tf_tolerance_s", self.tf_tolerance_s, 0.0, 1.0, unit="s")
        check_range("odometry_timeout_s", self.odometry_timeout_s, 0.05, 3600.0, unit="s")


class RosTfBuffer:
    """Odometry + static extrinsics as an :class:`OdometryTfBuffer`.

    Parameters (declared on ``node``):
        odometry_topic: LIO-SAM's odometry (default ``/lio_sam/mapping/odometry``, BEST_EFFORT).
        odometry_pose_frame: ``base`` or ``lidar``: whose pose the odometry reports (LIO-SAM reports
            the LiDAR's, under a hard-coded child frame name, so the name is not trusted).
        tf_window_s: odometry history kept [s] (0.5..600).
        tf_tolerance_s: how far a lookup may reach past the newest sample [s] (0..1).
        odometry_timeout_s: no odometry for this long (wall time) -> "odometry lost" in
            ``/diagnostics`` [s] (0.05..3600).
    """

    #: a backward jump of the node's clock larger than this resets the node's time-keyed state [s]
    CLOCK_JUMP_S = 1.0

    def __init__(self, node: Node, robot: RobotConfig, odometry_topic: str = "/lio_sam/mapping/odometry") -> None:
        p = declare_config(node, OdometryParams, defaults=OdometryParams(odometry_topic=odometry_topic))
        topic, pose_frame, window_s, tol_s = p.odometry_topic, p.odometry_pose_frame, p.tf_window_s, p.tf_tolerance_s
        self.timeout_s = p.odometry_timeout_s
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
        self._reset_listeners: list = []
        self.drops: Counter[str] = Counter()
        self.resets = 0
        self.last_reset = ""
        self._started = time.monotonic()
        self._last_wall: float | None = None  # time.monotonic() of the last good sample
        self.sub = node.create_subscription(Odometry, topic, self._on_odometry, ODOMETRY_QOS)
        self._jump = node.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(seconds=-self.CLOCK_JUMP_S), on_clock_change=False),
            post_callback=self._on_clock_jump,
        )

    def _on_odometry(self, msg: Odometry) -> None:
        try:
            T = transform_from_odometry(msg)
        except ConversionError as exc:
            self.drops["bad_odometry"] += 1
            self._log.warn("bad_odometry", f"dropping odometry: {exc}")
            return
        stamp = stamp_to_ns(msg.header.stamp)
        before = dict(self.buffer.drops)
        if self.buffer.add_odometry(stamp, T) == RESET:
            self._notify_reset(f"odometry jumped back in time to {stamp * 1e-9:.3f} s (bag loop?)")
        for cause in ("out_of_order", "bad_pose"):
            if self.buffer.drops[cause] > before.get(cause, 0):
                self._log.warn(cause, f"dropping odometry at {stamp * 1e-9:.3f} s: "
                               + ("older than the newest sample" if cause == "out_of_order" else "not a rigid transform"))
        self._last_wall = time.monotonic()
        for fn in self._listeners:
            fn()

    def _on_clock_jump(self, jump: TimeJump) -> None:
        if jump.clock_change in (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED):
            return
        self.reset(f"clock jumped back by {-jump.delta.nanoseconds * 1e-9:.2f} s (bag loop or simulator restart?)")

    def reset(self, reason: str) -> None:
        """Forget the odometry and tell every reset listener (time went backwards)."""
        self.buffer.clear()
        self._notify_reset(reason)

    def _notify_reset(self, reason: str) -> None:
        self.resets += 1
        self.last_reset = reason
        self._node.get_logger().warning(f"{reason}: odometry buffer and time-keyed state reset")
        for fn in self._reset_listeners:
            fn()

    def add_listener(self, fn) -> None:
        """Call ``fn()`` after every odometry sample (to retry work that waited for a pose)."""
        self._listeners.append(fn)

    def add_reset_listener(self, fn) -> None:
        """Call ``fn()`` when time went backwards (after the buffer was cleared): drop what is
        keyed by time of the old timeline."""
        self._reset_listeners.append(fn)

    def odometry_silence_s(self) -> float:
        """Wall time since the last good odometry sample (since start-up when none came) [s]."""
        return time.monotonic() - (self._last_wall if self._last_wall is not None else self._started)

    def diagnostics(self) -> tuple[dict[str, str], str]:
        """Values for ``/diagnostics`` and a problem ("" when none): odometry lost or never received."""
        values = {f"dropped/odometry_{k}": str(v) for k, v in {**self.drops, **self.buffer.drops}.items() if v}
        values["odometry/resets"] = str(self.resets)
        if self.last_reset:
            values["odometry/last_reset"] = self.last_reset
        silence = self.odometry_silence_s()
        values["odometry/silence [s]"] = f"{silence:.2f}"
        problem = ""
        if silence > self.timeout_s:
            problem = (f"odometry lost: none for {silence:.1f} s" if self._last_wall is not None
                       else f"no odometry received yet ({silence:.1f} s)")
        return values, problem

    def is_ahead(self, stamp_ns: int) -> bool:
        """True when ``stamp_ns`` is newer than the newest odometry: the pose may still arrive."""
        latest = self.buffer.latest_stamp_ns
        return latest is None or stamp_ns > latest + self.buffer.tolerance_ns

    def add_odometry(self, stamp_ns: int, T: np.ndarray) -> str:
        return self.buffer.add_odometry(stamp_ns, T)

    def lookup(self, target: str, source: str, stamp_ns: int) -> np.ndarray:
        return self.buffer.lookup(target, source, stamp_ns)
