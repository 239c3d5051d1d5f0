"""Messages of the simulator (the ``sim`` node and ``splatblox-sim-bag``): sensor events to
messages, /cmd_vel to a command, /clock, ground truth. Added by the simulator's area; the only
place where its message fields are touched.

Topics (relative names, remappable):

- ``ouster/points`` sensor_msgs/PointCloud2, OS1 layout, organized beams x columns, frame ``os_sensor``
- ``camera/image_raw`` Image rgb8 (or ``camera/image_raw/compressed`` CompressedImage jpeg), and
  ``camera/camera_info``, frame ``camera_optical_frame``
- ``lio_sam/mapping/odometry`` nav_msgs/Odometry in ``odom`` (child ``base_link`` or the LiDAR frame)
- ``sim/ground_truth/odometry`` the true pose; ``sim/ground_truth/class_image`` mono8 class ids
  (or ``.../compressed`` png); ``sim/ground_truth/traversability`` OccupancyGrid 0 free, 50
  pliable, 100 rigid; ``sim/scenario`` std_msgs/String JSON; ``sim/goal_pose``; ``sim/waypoints``
"""

from __future__ import annotations

import json

import cv2
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CompressedImage
from std_msgs.msg import Header, String

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.camera_info import info_from_camera
from splatblox_ros.convert.geometry import odometry_from_transform, pose_stamped
from splatblox_ros.convert.image import array_to_image, rgb_to_compressed
from splatblox_ros.convert.navigation import path_msg
from splatblox_ros.convert.occupancy import occupancy_values_to_msg
from splatblox_ros.convert.pointcloud import array_to_cloud
from splatblox_ros.convert.time import make_header, ns_to_stamp
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.transforms import pose2d

TOPICS = {
    "points": "ouster/points",
    "image": "camera/image_raw",
    "image_compressed": "camera/image_raw/compressed",
    "camera_info": "camera/camera_info",
    "odometry": "lio_sam/mapping/odometry",
    "gt_odometry": "sim/ground_truth/odometry",
    "gt_class": "sim/ground_truth/class_image",
    "gt_class_compressed": "sim/ground_truth/class_image/compressed",
    "gt_traversability": "sim/ground_truth/traversability",
    "scenario": "sim/scenario",
    "goal": "sim/goal_pose",
    "waypoints": "sim/waypoints",
}


def clock_msg(stamp_ns: int) -> Clock:
    return Clock(clock=ns_to_stamp(stamp_ns))


def mono_to_png(arr: np.ndarray, header: Header) -> CompressedImage:
    """[H, W] uint8 as a lossless png CompressedImage."""
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(arr, np.uint8))
    if not ok:
        raise ConversionError(f"could not encode a {arr.shape} mono image as png")
    msg = CompressedImage()
    msg.header = header
    msg.format = "mono8; png compressed"
    msg.data = buf.tobytes()
    return msg


def traversability_msg(grid: Grid2D, header: Header):
    """OccupancyGrid of a ground-truth traversability grid (codes 0/1/2 -> 0/50/100)."""
    return occupancy_values_to_msg(grid, np.array([0, 50, 100], np.int8)[np.minimum(grid.data, 2)], header)


class SimMessages:
    """Builds the messages of a :class:`splatblox_ros.sim.runner.Simulator`'s events.

    ``compressed``: camera as CompressedImage jpeg and the class image as png (bags);
    otherwise raw Image rgb8 / mono8 (the live node). ``odometry_pose_frame``: ``base`` or ``lidar``.
    """

    def __init__(self, sim, compressed: bool = False, jpeg_quality: int = 85, odometry_pose_frame: str = "base") -> None:
        if odometry_pose_frame not in ("base", "lidar"):
            raise ValueError(f"odometry_pose_frame must be 'base' or 'lidar', got {odometry_pose_frame!r}")
        self.sim = sim
        r = sim.robot
        self.compressed = compressed
        self.jpeg_quality = int(jpeg_quality)
        self.pose_frame = odometry_pose_frame
        self.frame_odom = "odom"
        self.frame_base = r.frame("base")
        self.frame_lidar = r.frames.get("lidar_alias", r.frame("lidar"))
        self.frame_camera = r.frame("camera")
        self.frame_odom_child = self.frame_base if odometry_pose_frame == "base" else r.frame("lidar")

    def static_messages(self, stamp_ns: int) -> list[tuple[str, object, int]]:
        """Scenario description, goal, waypoints and the ground-truth traversability grid."""
        sc = self.sim.scenario
        h = make_header(self.frame_odom, stamp_ns)
        gx, gy, gyaw = sc.goal
        out = [
            (TOPICS["scenario"], String(data=json.dumps(sc.summary(), sort_keys=True)), stamp_ns),
            (TOPICS["goal"], pose_stamped(pose2d(gx, gy, gyaw), h), stamp_ns),
            (TOPICS["waypoints"], path_msg(np.asarray(sc.waypoints), h), stamp_ns),
            (TOPICS["gt_traversability"], traversability_msg(sc.world.traversability_grid(sc.grid_resolution), h), stamp_ns),
        ]
        return out

    def event_messages(self, ev) -> list[tuple[str, object, int]]:
        """(topic, message, stamp_ns) for one simulator event."""
        from splatblox_ros.sim.runner import CameraEvent, LidarEvent, OdometryEvent  # noqa: PLC0415 - avoid import cycles

        t = ev.stamp_ns
        if isinstance(ev, OdometryEvent):
            T = ev.T_odom_base
            T_true = ev.T_true
            if self.pose_frame == "lidar":
                T = T @ self.sim.robot.T_base_lidar
                T_true = T_true @ self.sim.robot.T_base_lidar
            h = make_header(self.frame_odom, t)
            return [
                (TOPICS["odometry"], odometry_from_transform(T, h, self.frame_odom_child, ev.twist), t),
                (TOPICS["gt_odometry"], odometry_from_transform(T_true, h, self.frame_odom_child, ev.twist), t),
            ]
        if isinstance(ev, LidarEvent):
            scan = ev.scan
            return [(TOPICS["points"], array_to_cloud(scan.reshape(-1), make_header(self.frame_lidar, t), height=scan.shape[0], is_dense=True), t)]
        if isinstance(ev, CameraEvent):
            h = make_header(self.frame_camera, t)
            f = ev.frame
            info = (TOPICS["camera_info"], info_from_camera(self.sim.camera, h), t)
            if self.compressed:
                return [
                    (TOPICS["image_compressed"], rgb_to_compressed(f.rgb, h, "jpeg", self.jpeg_quality), t), info,
                    (TOPICS["gt_class_compressed"], mono_to_png(f.class_id, h), t),
                ]
            return [(TOPICS["image"], array_to_image(f.rgb, "rgb8", h), t), info, (TOPICS["gt_class"], array_to_image(f.class_id, "mono8", h), t)]
        raise TypeError(f"unknown simulator event {type(ev).__name__}")
