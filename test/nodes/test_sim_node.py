"""The ``sim`` node over real DDS: clock, sensors, odometry, ground truth; /cmd_vel drives the robot."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import Twist
from nav_msgs.msg import OccupancyGrid, Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import String

from splatblox_ros.convert.geometry import transform_from_odometry
from splatblox_ros.convert.pointcloud import OS1_DTYPE, cloud_to_array
from splatblox_ros.convert.time import stamp_to_ns
from splatblox_ros.nodes.sim import SimNode
from splatblox_ros.ros.params import ParameterError
from splatblox_ros.ros.qos import CLOCK_QOS, COMMAND_QOS, GOAL_QOS, ODOMETRY_QOS, SENSOR_QOS
from splatblox_ros.sim.odometry import OdometryConfig
from splatblox_ros.sim.runner import SimConfig
from test.rosutil import RosHarness

pytestmark = pytest.mark.ros


@pytest.fixture
def ros():
    h = RosHarness()
    yield h
    h.close()


PARAMS = {"scenario": "S4", "seed": 2, "lidar_columns": 512, "real_time_factor": 0.0, "camera_rate_hz": 5.0}


def test_sim_node_publishes_and_drives(ros):
    clock = ros.subscribe(Clock, "/clock", CLOCK_QOS)
    points = ros.subscribe(PointCloud2, "/ouster/points", SENSOR_QOS)
    images = ros.subscribe(Image, "/camera/image_raw", SENSOR_QOS)
    classes = ros.subscribe(Image, "/sim/ground_truth/class_image", SENSOR_QOS)
    info = ros.subscribe(CameraInfo, "/camera/camera_info", SENSOR_QOS)
    odom = ros.subscribe(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
    scen = ros.subscribe(String, "/sim/scenario", GOAL_QOS)
    trav = ros.subscribe(OccupancyGrid, "/sim/ground_truth/traversability", GOAL_QOS)
    cmd = ros.publisher(Twist, "/cmd_vel", COMMAND_QOS)
    node = ros.make(SimNode, PARAMS)
    assert ros.wait_for_subscribers(cmd)
    assert ros.wait_for(lambda: len(odom) >= 3 and len(points) >= 2 and len(images) >= 1 and scen and trav, timeout=60)
    # the cloud: OS1 layout, organized 32 x 512, in os_sensor, stamped in simulated time
    msg = points[-1][1]
    assert (msg.height, msg.width, msg.point_step, msg.header.frame_id) == (32, 512, 48, "os_sensor")
    arr = cloud_to_array(msg)
    assert arr.dtype.names == OS1_DTYPE.names and np.count_nonzero(arr["range"]) > 1000
    assert stamp_to_ns(msg.header.stamp) >= 100_000_000_000
    assert images[-1][1].encoding == "rgb8" and classes and info[-1][1].header.frame_id == "camera_optical_frame"
    assert odom[-1][1].header.frame_id == "odom" and odom[-1][1].child_frame_id == "base_link"
    s = json.loads(scen[0][1].data)
    assert s["name"] == "S4" and s["seed"] == 2 and len(s["goal"]) == 3
    assert set(np.unique(np.asarray(trav[0][1].data))) == {0, 50, 100}
    # clock advances monotonically, sensors at the clock's stamps
    stamps = [stamp_to_ns(m.clock) for _, m in clock]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    # a command moves the robot forward (x grows in odom), a NaN command is dropped, not fatal
    x0 = transform_from_odometry(odom[-1][1])[0, 3]
    bad = Twist()
    bad.linear.x = float("nan")
    cmd.publish(bad)
    go = Twist()
    go.linear.x = 0.8
    n0 = len(odom)

    def moved():
        cmd.publish(go)
        return len(odom) > n0 + 10 and transform_from_odometry(odom[-1][1])[0, 3] > x0 + 0.3

    assert ros.wait_for(moved, timeout=90, period=0.05)
    assert node._sim.collisions == 0


def test_sim_node_rejects_bad_parameters(ros):
    with pytest.raises(ParameterError, match="lidar_columns"):
        ros.make(SimNode, {"lidar_columns": 1000})
    with pytest.raises(ParameterError, match="real_time_factor"):
        ros.make(SimNode, {"real_time_factor": -1.0})


def test_yaml_mirrors_the_parameters():
    p = yaml.safe_load((Path(__file__).resolve().parents[2] / "config" / "sim.yaml").read_text())["sim"]["ros__parameters"]
    fields = {f.name for f in dataclasses.fields(SimConfig)}
    assert fields <= set(p)

    assert set(p["odometry"]) == {f.name for f in dataclasses.fields(OdometryConfig)}
    cfg = SimConfig(**{k: v for k, v in p.items() if k in fields and k != "odometry"})
    assert cfg == SimConfig(), "the YAML holds the defaults"
