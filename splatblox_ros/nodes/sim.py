"""Node ``sim``: the outdoor simulator in the loop, in simulated time.

Publishes (relative names, remappable), all stamped with simulated time:
    ``clock`` (rosgraph_msgs/Clock) every physics tick; run the other nodes with ``use_sim_time:=true``;
    ``ouster/points`` (PointCloud2, OS1 layout, organized 32 x columns, frame ``os_sensor``);
    ``camera/image_raw`` (Image rgb8) or ``camera/image_raw/compressed`` (jpeg), ``camera/camera_info``;
    ``lio_sam/mapping/odometry`` (nav_msgs/Odometry in ``odom``) at the LiDAR rate;
    ground truth: ``sim/ground_truth/odometry``, ``sim/ground_truth/class_image`` (mono8),
    and, latched, ``sim/ground_truth/traversability`` (OccupancyGrid 0/50/100), ``sim/scenario``
    (String JSON), ``sim/goal_pose``, ``sim/waypoints``.
Subscribes: ``cmd_vel`` (geometry_msgs/Twist, or TwistStamped with ``cmd_vel_stamped``); a command
older than ``cmd_timeout_s`` of simulated time is replaced by zero.

The node itself runs on the wall clock (do not set ``use_sim_time`` on it): every
``1 / (physics_rate_hz * real_time_factor)`` seconds it advances one physics tick; a tick that
renders sensors can take longer, and the simulation then runs slower than real time, consistently.
Parameters mirror :class:`splatblox_ros.sim.runner.SimConfig` (``odometry.*`` nested) plus the node
parameters above; see ``config/sim.yaml`` and ``docs/sim.md``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2
from std_msgs.msg import String

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.navigation import cmd_from_twist
from splatblox_ros.convert.sim import TOPICS, SimMessages, clock_msg
from splatblox_ros.core.checks import check_choice, check_range
from splatblox_ros.ros.diagnostics import OK, WARN, Diagnostics
from splatblox_ros.ros.log import Throttled
from splatblox_ros.ros.main import run_node
from splatblox_ros.ros.params import declare_config
from splatblox_ros.ros.qos import CLOCK_QOS, COMMAND_QOS, GOAL_QOS, ODOMETRY_QOS, SENSOR_PUB_QOS
from splatblox_ros.sim.runner import SimConfig, Simulator

_TYPES = {
    "points": (PointCloud2, SENSOR_PUB_QOS), "image": (Image, SENSOR_PUB_QOS), "image_compressed": (CompressedImage, SENSOR_PUB_QOS),
    "camera_info": (CameraInfo, SENSOR_PUB_QOS), "odometry": (Odometry, ODOMETRY_QOS), "gt_odometry": (Odometry, ODOMETRY_QOS),
    "gt_class": (Image, SENSOR_PUB_QOS), "gt_class_compressed": (CompressedImage, SENSOR_PUB_QOS),
    "gt_traversability": (OccupancyGrid, GOAL_QOS), "scenario": (String, GOAL_QOS), "goal": (PoseStamped, GOAL_QOS),
    "waypoints": (Path, GOAL_QOS),
}


@dataclass(frozen=True)
class SimIoConfig:
    """Node plumbing (the simulation itself is ``SimConfig``).

    Attributes:
        real_time_factor: simulated seconds per wall second [1], [0, 100] (0: as fast as possible).
        cmd_timeout_s: a command older than this is replaced by zero velocity [s], > 0.
        cmd_vel_stamped: subscribe to TwistStamped instead of Twist.
        compressed_images: publish the camera as jpeg (``camera/image_raw/compressed``).
        odometry_pose_frame: ``base`` or ``lidar``: whose pose the odometry reports (``lidar``, as LIO-SAM).
        publish_ground_truth: also publish the ground-truth odometry and class image.
    """

    real_time_factor: float = 1.0
    cmd_timeout_s: float = 0.5
    cmd_vel_stamped: bool = False
    compressed_images: bool = False
    odometry_pose_frame: str = "base"
    publish_ground_truth: bool = True

    def __post_init__(self) -> None:
        check_range("real_time_factor", self.real_time_factor, 0.0, 100.0, hint="0 = as fast as possible")
        check_range("cmd_timeout_s", self.cmd_timeout_s, 0.0, None, lo_open=True, unit="s")
        check_choice("odometry_pose_frame", self.odometry_pose_frame, ("base", "lidar"))


class SimNode(Node):
    NODE_NAME = "sim"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        self._cfg = declare_config(self, SimConfig)
        io = declare_config(self, SimIoConfig)
        rtf, stamped, compressed, pose_frame = io.real_time_factor, io.cmd_vel_stamped, io.compressed_images, io.odometry_pose_frame
        self._cmd_timeout_ns = int(io.cmd_timeout_s * 1e9)
        self._gt = io.publish_ground_truth
        self._sim = Simulator(self._cfg)
        self._msgs = SimMessages(self._sim, compressed=compressed, odometry_pose_frame=pose_frame)
        self._log = Throttled(self.get_logger())
        self._diag = Diagnostics(self, self.NODE_NAME)
        self._pubs = {key: self.create_publisher(t, TOPICS[key], q) for key, (t, q) in _TYPES.items()
                      if (compressed or "compressed" not in key) and (not compressed or key not in ("image", "gt_class"))
                      and (self._gt or key not in ("gt_odometry", "gt_class", "gt_class_compressed"))}
        self._topic_key = {TOPICS[k]: k for k in self._pubs}
        self._pub_clock = self.create_publisher(Clock, "clock", CLOCK_QOS)
        self._cmd = (0.0, 0.0, 0.0)
        self._cmd_ns = -(1 << 62)
        msg_type = TwistStamped if stamped else Twist
        self._sub_cmd = self.create_subscription(msg_type, "cmd_vel", self._on_cmd, COMMAND_QOS)
        self._publish(self._msgs.static_messages(self._sim.now_ns))
        self._pending = self._sim.sense()
        period = self._sim.dt / rtf if rtf > 0 else 1e-4
        self._timer = self.create_timer(period, self._on_tick)
        sc = self._sim.scenario
        self.get_logger().info(
            f"scenario {sc.name} (seed {sc.seed}, robot {self._sim.robot.name}): start {sc.start}, goal {sc.goal}; "
            f"{self._cfg.physics_rate_hz:g} Hz physics at real-time factor {rtf:g}"
        )

    def _on_cmd(self, msg: Twist | TwistStamped) -> None:
        try:
            self._cmd = cmd_from_twist(msg)
        except ConversionError as exc:
            self._log.warn("cmd", f"dropping cmd_vel: {exc}")
            self._diag.drop("bad_cmd_vel")
            return
        self._cmd_ns = self._sim.now_ns
        self._diag.tick("cmd_vel")

    def _publish(self, items) -> None:
        for topic, msg, _ in items:
            key = self._topic_key.get(topic)
            if key is not None:
                self._pubs[key].publish(msg)

    def _on_tick(self) -> None:
        t0 = time.perf_counter()
        for ev in self._pending:  # sensors of the current tick go out with its clock
            self._publish(self._msgs.event_messages(ev))
        self._pub_clock.publish(clock_msg(self._sim.now_ns))
        cmd = self._cmd if self._sim.now_ns - self._cmd_ns <= self._cmd_timeout_ns else (0.0, 0.0, 0.0)
        self._pending = self._sim.step(cmd)
        step = self._sim.last_step
        if step.collided:
            self._diag.tick("collision")
            self._log.warn("collision", f"collision with {', '.join(step.classes)} at ({step.state.x:.2f}, {step.state.y:.2f})")
        self._diag.set("collisions", self._sim.collisions)
        self._diag.set("sim_time_s", round(self._sim.now_ns * 1e-9, 3))
        self._diag.timing("tick", (time.perf_counter() - t0) * 1e3)
        self._diag.status(WARN if step.collided else OK, "in collision" if step.collided else "running")


def main(args=None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
