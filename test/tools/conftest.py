"""Fixtures for the bag tools: a small multi-topic bag written in the test with rosbags (via bagio)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from splatblox_ros.bag.messages import serialize
from splatblox_ros.bag.writer import write_bag
from splatblox_ros.convert.pointcloud import OS1_DTYPE, array_to_cloud
from splatblox_ros.convert.time import make_header

T0_NS = 1_700_000_000_000_000_000  # bag start, ns since the epoch
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

# Topic -> (rate [Hz], type name) of the sample bag.
SAMPLE_TOPICS = {
    "/ouster/points": (10.0, "sensor_msgs/msg/PointCloud2"),
    "/camera/image_raw": (10.0, "sensor_msgs/msg/Image"),
    "/camera/camera_info": (10.0, "sensor_msgs/msg/CameraInfo"),
    "/lio_sam/mapping/odometry": (50.0, "nav_msgs/msg/Odometry"),
    "/chatter": (20.0, "std_msgs/msg/String"),
}


def wire_form(data: bytes) -> bytes:
    """CDR bytes as DDS (Fast DDS) delivers them: zero-padded to a multiple of 4 bytes."""
    return bytes(data) + b"\0" * (-len(data) % 4)


def sample_messages(duration_s: float = 1.0, seed: int = 0, wire: bool = True) -> list[tuple]:
    """(topic, msg_or_bytes, stamp_ns[, type]) for a ``duration_s`` bag, time-ordered.

    Clouds are OS1-layout 16 x 64 points, images 40 x 30 rgb8 with random pixels; the odometry is
    serialized by the rosbags typestore (not rclpy), so the bag mixes both serializers. With ``wire``
    every payload is stored in its DDS wire form, so a replay/record round trip must give it back
    byte for byte.
    """
    rng = np.random.default_rng(seed)
    store = get_typestore(Stores.ROS2_JAZZY)
    Odometry = store.types["nav_msgs/msg/Odometry"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    out: list[tuple[int, str, object]] = []
    for topic, (hz, type_name) in SAMPLE_TOPICS.items():
        n = int(round(duration_s * hz))
        for i in range(n):
            stamp = T0_NS + int(round(i * 1e9 / hz)) + 1000 * len(topic)  # topics interleave, never tie
            header = make_header("os_sensor", stamp)
            if type_name.endswith("PointCloud2"):
                arr = np.zeros(16 * 64, OS1_DTYPE)
                for name in ("x", "y", "z", "intensity"):
                    arr[name] = rng.normal(size=arr.shape).astype(np.float32)
                arr["ring"] = np.repeat(np.arange(16), 64)
                msg: object = array_to_cloud(arr, header, height=16)
            elif type_name.endswith("Image"):
                msg = Image(header=header, height=30, width=40, encoding="rgb8", step=120)
                msg.data = rng.integers(0, 256, 30 * 120, dtype=np.uint8).tobytes()
            elif type_name.endswith("CameraInfo"):
                msg = CameraInfo(header=header, width=40, height=30, distortion_model="plumb_bob")
                msg.d = [0.1, -0.05, 0.0, 0.0, 0.0]
                msg.k = [30.0, 0.0, 20.0, 0.0, 30.0, 15.0, 0.0, 0.0, 1.0]
            elif type_name.endswith("Odometry"):
                sec, nsec = divmod(stamp, 1_000_000_000)
                odo = Odometry(
                    header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id="odom"),
                    child_frame_id="os_sensor",
                    pose=store.types["geometry_msgs/msg/PoseWithCovariance"](
                        pose=store.types["geometry_msgs/msg/Pose"](
                            position=store.types["geometry_msgs/msg/Point"](x=0.1 * i, y=0.0, z=0.0),
                            orientation=store.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                        ),
                        covariance=np.zeros(36),
                    ),
                    twist=store.types["geometry_msgs/msg/TwistWithCovariance"](
                        twist=store.types["geometry_msgs/msg/Twist"](
                            linear=store.types["geometry_msgs/msg/Vector3"](x=1.0, y=0.0, z=0.0),
                            angular=store.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                        ),
                        covariance=np.zeros(36),
                    ),
                )
                msg = bytes(store.serialize_cdr(odo, type_name))
            else:
                msg = String(data="x" * int(rng.integers(0, 40)) + f" #{i}")
            out.append((stamp, topic, msg))
    out.sort(key=lambda x: x[0])
    items = []
    for stamp, topic, msg in out:
        type_name = SAMPLE_TOPICS[topic][1]
        data = msg if isinstance(msg, bytes) else serialize(msg)
        items.append((topic, wire_form(data) if wire else data, stamp, type_name))
    return items


@pytest.fixture
def sample_bag(tmp_path: Path) -> Path:
    """A 1 s bag with 5 topics (PointCloud2, Image, CameraInfo, Odometry, String), all offered reliable."""
    path = tmp_path / "sample"
    write_bag(path, sample_messages(), qos={t: [RELIABLE] for t in SAMPLE_TOPICS})
    return path


def run_tool(*args: str, timeout: float = 60.0, **kw) -> subprocess.CompletedProcess:
    """Run a console script's main() in a fresh interpreter (same DDS domain as this test process)."""
    return subprocess.run(
        [sys.executable, "-m", *args], capture_output=True, text=True, timeout=timeout, env=dict(os.environ), **kw
    )


def start_tool(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
        **kw,
    )
