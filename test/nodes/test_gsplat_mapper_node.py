"""The gsplat_mapper node over real DDS: scans, cost images, camera info and odometry in, ESDF out."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, PointCloud2

from splatblox_ros.convert.camera_info import info_from_camera
from splatblox_ros.convert.esdf import esdf_from_cloud
from splatblox_ros.convert.geometry import odometry_from_transform
from splatblox_ros.convert.image import array_to_image
from splatblox_ros.convert.pointcloud import cloud_to_array, xyz_to_cloud
from splatblox_ros.convert.time import make_header, stamp_to_ns
from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.transforms import apply, invert, pose2d
from splatblox_ros.core.traversability import TraversabilityConfig
from splatblox_ros.nodes.gsplat_mapper import GSplatMapperNode
from splatblox_ros.ros.params import ParameterError
from splatblox_ros.ros.qos import MAP_QOS, ODOMETRY_QOS, SENSOR_PUB_QOS, SENSOR_QOS
from test.core.traversability.scene import GRASS, PILLAR, cost_image, scene_points

pytestmark = pytest.mark.ros
MS = 1_000_000

PARAMS = {"mapper.backend": "projected", "robot": "ghost", "sync.tolerance": 0.04}


class Feeder:
    """Publishes a static robot's odometry, scans and cost images with consistent stamps."""

    def __init__(self, ros):
        self.ros = ros
        self.robot = load_robot("ghost")
        self.camera = self.robot.camera_model()
        self.T_odom_base = pose2d(0.0, 0.0, 0.0, z=0.5)
        self.frame = scene_points()
        self.T_odom_lidar = self.T_odom_base @ self.robot.T_base_lidar
        self.T_odom_cam = self.T_odom_base @ self.robot.T_base_camera
        self.points_lidar = apply(invert(self.T_odom_lidar), self.frame.points_odom).astype(np.float32)
        self.cost = cost_image(self.frame, self.camera, self.T_odom_cam)
        self.odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
        self.scan = ros.publisher(PointCloud2, "/ouster/points", SENSOR_PUB_QOS)
        self.image = ros.publisher(Image, "/traversability/cost_image", SENSOR_PUB_QOS)
        self.info = ros.publisher(CameraInfo, "/camera/camera_info", SENSOR_PUB_QOS)
        for p in (self.odom, self.scan, self.image, self.info):
            assert ros.wait_for_subscribers(p), "the node did not subscribe"
        self.t0 = time.time_ns()

    def odometry(self, t_ns):
        self.odom.publish(odometry_from_transform(self.T_odom_base, make_header("odom", t_ns), "base_link"))

    def camera_info(self, t_ns, camera=None):
        self.info.publish(info_from_camera(camera or self.camera, make_header("camera_optical_frame", t_ns)))

    def send_scan(self, t_ns):
        self.scan.publish(xyz_to_cloud(self.points_lidar, make_header("os_sensor", t_ns)))

    def send_image(self, t_ns, img=None):
        self.image.publish(array_to_image(self.cost if img is None else img, "32FC1", make_header("camera_optical_frame", t_ns)))

    def run(self, seconds: float, image_every: int = 3, image_offset_ns: int = 20 * MS, img=None):
        """10 Hz scans and 20 Hz odometry in real time; a cost image after every ``image_every`` scans."""
        scan_stamps = []
        for k in range(int(seconds * 10)):
            t = time.time_ns()
            self.odometry(t - 50 * MS)
            self.odometry(t)
            self.camera_info(t)
            self.send_scan(t)
            scan_stamps.append(t)
            if k % image_every == image_every - 1:
                self.send_image(t - image_offset_ns, img)  # the segmentation's image stamp, a little earlier
            self.odometry(t + 10 * MS)
            time.sleep(0.1)
        return scan_stamps


def test_esdf_out_with_the_scan_stamp_and_the_scene_geometry(ros):
    node = ros.make(GSplatMapperNode, PARAMS)
    esdf = ros.subscribe(PointCloud2, "/gsplat/esdf", MAP_QOS)
    cloud = ros.subscribe(PointCloud2, "/gsplat/cost_cloud", SENSOR_QOS)
    rendered = ros.subscribe(Image, "/gsplat/rendered_cost", SENSOR_QOS)
    feed = Feeder(ros)
    stamps = feed.run(2.5)
    assert ros.wait_for(lambda: len(esdf) >= 4, timeout=15.0), f"only {len(esdf)} ESDFs; drops {dict(node._diag.drops)}"
    msg = esdf[-1][1]
    assert msg.header.frame_id == "odom" and stamp_to_ns(msg.header.stamp) in stamps
    g = esdf_from_cloud(msg)
    assert g.resolution == pytest.approx(0.05)
    px, py, pr = PILLAR
    # The pillar's visible surface is lethal (its hollow inside has no points: unknown, not free).
    assert g.sample(np.array([[px - pr + 0.02, py]]))[0] <= 0.0
    assert not (g.sample(np.array([[px, py]]))[0] > 0.0)
    for r_out in (0.5, 0.8):  # clearance to the pillar surface, from the true geometry
        d = g.sample(np.array([[px - r_out, py], [px, py - r_out]]))
        np.testing.assert_allclose(d, r_out - pr, atol=0.1)
    qx, qy, _ = GRASS
    d_grass = g.sample(np.array([[qx, qy]]))[0]
    assert 0.0 < d_grass <= 0.25 * TraversabilityConfig().d_max + 1e-6  # tall grass: not lethal, capped at (1 - 0.75) * d_max
    assert np.isnan(g.sample(np.array([[-0.5, 0.0]]))[0])  # behind the robot: outside F
    # Optional outputs, since they were subscribed to.
    assert ros.wait_for(lambda: cloud and rendered, timeout=5.0)
    arr = cloud_to_array(cloud[-1][1])
    assert set(arr.dtype.names) >= {"x", "y", "z", "cost", "opacity"} and len(arr) > 1000
    img = rendered[-1][1]
    assert (img.width, img.height, img.encoding) == (feed.camera.width, feed.camera.height, "32FC1")
    # The node records an update after publishing its ESDF and optional outputs: wait for the record.
    assert ros.wait_for(lambda: int(node._diag.summary().get("updates", 0)) >= 4, timeout=5.0), node._diag.summary()
    assert "time/grid_esdf median [ms]" in node._diag.summary()


def test_bad_pairs_are_dropped_and_the_node_keeps_running(ros):
    node = ros.make(GSplatMapperNode, PARAMS)
    esdf = ros.subscribe(PointCloud2, "/gsplat/esdf", MAP_QOS)
    feed = Feeder(ros)
    t = time.time_ns()
    # 1. A cost image before any camera info.
    feed.odometry(t - 100 * MS)
    feed.send_scan(t)
    feed.odometry(t + 100 * MS)
    time.sleep(0.2)
    feed.send_image(t)
    assert ros.wait_for(lambda: node._diag.drops.get("no_camera_info", 0) >= 1, timeout=5.0), dict(node._diag.drops)
    # 2. A cost image whose size does not match the camera info.
    feed.camera_info(t)
    time.sleep(0.2)
    feed.send_scan(t + 100 * MS)
    time.sleep(0.2)
    feed.send_image(t + 90 * MS, np.zeros((10, 12), np.float32))
    assert ros.wait_for(lambda: node._diag.drops.get("size_mismatch", 0) >= 1, timeout=5.0), dict(node._diag.drops)
    # 3. A cost image far from every scan.
    feed.send_scan(t + 200 * MS)
    time.sleep(0.2)
    feed.send_image(t - 2_000 * MS + 300 * MS)
    feed.send_image(t + 150 * MS)  # 50 ms from both neighbours with a 40 ms tolerance below
    assert ros.wait_for(lambda: node._diag.drops.get("no_scan_within_tolerance", 0) >= 1, timeout=5.0), dict(node._diag.drops)
    # 4. No pose: a scan and image far past the odometry (no odometry arrives for them: pose_timeout).
    feed.send_scan(t + 5_000 * MS)
    time.sleep(0.2)
    feed.send_image(t + 5_000 * MS)
    assert ros.wait_for(lambda: node._diag.drops.get("pose_timeout", 0) >= 1, timeout=5.0), dict(node._diag.drops)
    assert not esdf
    # Then good data still produces an ESDF.
    feed.run(1.0, image_every=2)
    assert ros.wait_for(lambda: esdf, timeout=10.0), dict(node._diag.drops)


def test_no_camera_is_reported_in_diagnostics(ros):
    node = ros.make(GSplatMapperNode, {**PARAMS, "camera_timeout_s": 0.3})
    feed = Feeder(ros)
    for _ in range(5):
        t = time.time_ns()
        feed.odometry(t)
        feed.send_scan(t)
        time.sleep(0.1)
    assert ros.wait_for(lambda: "no cost image" in node._diag._message, timeout=5.0), node._diag._message


@pytest.mark.parametrize("name,value", [("traversability.d_max", -1.0), ("mapper.backend", "magic"),
                                        ("sync.tolerance", 20.0), ("mapper.sample_fraction", 2.0)])
def test_bad_parameters_fail_at_start_up_naming_the_parameter(ros, name, value):
    with pytest.raises(ParameterError, match=name.split(".")[-1]):
        ros.make(GSplatMapperNode, {**PARAMS, name: value})


def test_an_image_waiting_for_its_scan_is_not_flushed_while_an_update_held_the_node(ros):
    # Built but not spun: the test plays the executor, calling the callbacks in the order a single
    # thread would after a long update (timer first, then the scan that arrived during the update).
    node = GSplatMapperNode(context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in PARAMS.items()])
    try:
        s0 = time.time_ns()
        scan = lambda t: xyz_to_cloud(np.zeros((1, 3), np.float32), make_header("os_sensor", t))  # noqa: E731
        image = make_header("camera_optical_frame", s0 + 100 * MS)
        node._on_points(scan(s0))
        node._on_cost(array_to_image(np.zeros((4, 4), np.float32), "32FC1", image))
        assert node._sync.waiting  # the scan at the image's stamp is still to come
        flush_s = node.io.flush_after_s
        node._waiting_since = time.monotonic() - 2 * flush_s  # waited longer than flush_after_s ...
        node._free_since = time.monotonic()  # ... but an update held the node until now
        node._on_timer()
        assert node._sync.waiting and not node._diag.drops, dict(node._diag.drops)
        node._on_points(scan(s0 + 100 * MS))  # the scan queued during the update: an exact pair
        assert not node._sync.waiting and len(node._pending) == 1 and node._pending.items[0].dt_ns == 0
        # A node that was free all along decides after flush_after_s with the scans it has.
        node._pending.clear()
        node._on_cost(array_to_image(np.zeros((4, 4), np.float32), "32FC1", make_header("camera_optical_frame", s0 + 250 * MS)))
        node._waiting_since = node._free_since = time.monotonic() - 2 * flush_s
        node._on_timer()
        assert not node._sync.waiting and node._diag.drops["no_scan_within_tolerance"] == 1
    finally:
        node.destroy_node()


def test_the_node_module_imports_no_core_before_the_participant():
    # The node's DDS participant and /diagnostics publisher are made before the cores are imported
    # (torch, numba, scipy: seconds), so that a restarted node is discovered while they import (#20).
    code = ("import sys, splatblox_ros.nodes.gsplat_mapper; "
            "print(sorted(m for m in ('torch', 'numba', 'scipy.ndimage', 'splatblox_ros.core.pipeline') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True).stdout
    assert out.strip() == "[]", out


def test_no_status_before_the_node_is_complete_and_spun(ros):
    # The /diagnostics publisher exists from the start of the construction (above), but its first
    # status goes out only when the node spins, i.e. once it is built: "back" is never an early heartbeat.
    diag = ros.subscribe(DiagnosticArray, "/diagnostics", 10)
    node = GSplatMapperNode(context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in PARAMS.items()])
    mine = lambda: [st for _, m in list(diag) for st in m.status if st.name == "splatblox/gsplat_mapper"]  # noqa: E731
    try:
        assert ros.wait_for(lambda: node._diag._pub.get_subscription_count() >= 1, timeout=10.0)  # matched ...
        time.sleep(1.5)  # ... and past the 1 s period of its timer
        assert not mine(), "a status went out before the node spun"
    except BaseException:
        node.destroy_node()
        raise
    ros.add(node)
    assert ros.wait_for(lambda: mine(), timeout=5.0), "no status once spun"
    assert mine()[0].message.endswith("waiting for cost images")
