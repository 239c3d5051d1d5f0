"""The lidar_esdf node over real DDS: scans and odometry in, ESDF slice and costmap out."""

from __future__ import annotations

import numpy as np
import pytest
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import PointCloud2

from splatblox_ros.convert.esdf import esdf_from_cloud
from splatblox_ros.convert.geometry import odometry_from_transform
from splatblox_ros.convert.occupancy import occupancy_to_grid
from splatblox_ros.convert.pointcloud import OS1_DTYPE, array_to_cloud, xyz_to_cloud
from splatblox_ros.convert.time import make_header, stamp_to_ns
from splatblox_ros.core.robot import load_robot
from splatblox_ros.nodes.lidar_esdf import LidarEsdfNode
from splatblox_ros.ros.params import ParameterError
from splatblox_ros.ros.qos import MAP_QOS, ODOMETRY_QOS, SENSOR_PUB_QOS
from test.core.esdf.scene import Scene, os1_scan, pose

pytestmark = pytest.mark.ros
MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000
SCENE = Scene(cylinders=[(3.0, 0.0, 0.25, 2.0)])
PARAMS = {"robot": "ghost", "esdf.size_x": 10.0, "esdf.size_y": 10.0}


class Rig:
    def __init__(self, ros, params=None, subscribe=True):
        self.ros = ros
        self.node = ros.make(LidarEsdfNode, {**PARAMS, **(params or {})})
        self.robot = load_robot("ghost")
        self.T_odom_base = pose(0.0, 0.0, 0.0)
        self.T_odom_lidar = self.T_odom_base @ self.robot.T_base_lidar
        self.odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
        self.scan = ros.publisher(PointCloud2, "/ouster/points", SENSOR_PUB_QOS)
        self.esdf = self.costmap = None
        if subscribe:
            self.esdf = ros.subscribe(PointCloud2, "/lidar_esdf/esdf", MAP_QOS)
            self.costmap = ros.subscribe(OccupancyGrid, "/lidar_esdf/costmap", MAP_QOS)
        for p in (self.odom, self.scan):
            assert ros.wait_for_subscribers(p), "the node did not subscribe"
        if subscribe:
            assert ros.wait_for(lambda: self.node._pub_esdf.get_subscription_count() > 0)
            assert ros.wait_for(lambda: self.node._pub_costmap.get_subscription_count() > 0)

    def odometry(self, t_ns):
        self.odom.publish(odometry_from_transform(self.T_odom_base, make_header("odom", t_ns), "base_link"))

    def os1_cloud(self, t_ns, with_time=True):
        pts = os1_scan(SCENE, self.T_odom_lidar, noise=0.01)
        arr = np.zeros(len(pts), dtype=OS1_DTYPE)
        ok = np.isfinite(pts).all(axis=1)
        arr["x"], arr["y"], arr["z"] = np.where(ok[:, None], pts, 0.0).T  # no return: (0, 0, 0), as the driver
        if with_time:  # columns sweep over 100 ms
            arr["t"] = (np.arange(len(pts)) % 1024) * (100 * MS // 1024)
        return array_to_cloud(arr, make_header("os_sensor", t_ns), height=32)

    def stamps(self, box):
        return [stamp_to_ns(m.header.stamp) for _, m in list(box)]


def test_scans_in_esdf_and_costmap_out(ros) -> None:
    rig = Rig(ros)
    for k in range(3):
        t = T0 + k * 100 * MS
        rig.odometry(t - 20 * MS)
        rig.odometry(t + 120 * MS)  # covers the scan's sweep (per-point t up to 100 ms)
        rig.scan.publish(rig.os1_cloud(t))
        assert ros.wait_for(lambda t=t: t in rig.stamps(rig.esdf) and t in rig.stamps(rig.costmap), 10.0)
    _, msg = rig.esdf[-1]
    assert msg.header.frame_id == "odom"
    grid = esdf_from_cloud(msg)
    assert grid.resolution == pytest.approx(0.05, abs=1e-5)
    assert grid.shape == (200, 200)
    # the trunk at (3, 0), radius 0.25: inside it negative, 1 m in front of it about 1 m
    assert grid.sample(np.array([[2.8, 0.0]]))[0] < 0
    assert grid.sample(np.array([[1.75, 0.0]]))[0] == pytest.approx(1.0, abs=0.1)
    assert np.isnan(grid.data).any() and np.isfinite(grid.data).mean() > 0.3
    _, cmsg = rig.costmap[-1]
    assert cmsg.header.frame_id == "odom"
    occ = occupancy_to_grid(cmsg)
    assert occ.sample(np.array([[2.78, 0.0]]))[0] == 100  # lethal
    assert occ.sample(np.array([[1.0, 0.0]]))[0] == 0  # 1.75 m clear of the trunk: past the inflation
    assert -1 in occ.data  # unknown cells


def test_scan_before_its_pose_waits_and_is_retried(ros) -> None:
    rig = Rig(ros, {"pending_timeout_s": 3.0})
    t = T0 + 500 * MS
    rig.scan.publish(rig.os1_cloud(t, with_time=False))
    assert ros.wait_for(lambda: len(rig.node._pending) == 1, 5.0)
    assert not rig.esdf
    rig.odometry(t - 10 * MS)
    rig.odometry(t + 10 * MS)
    assert ros.wait_for(lambda: t in rig.stamps(rig.esdf), 5.0), "the waiting scan was not integrated"
    # the retry publishes from inside the integration and leaves the queue right after: wait for that
    assert ros.wait_for(lambda: not rig.node._pending, 2.0)


def test_scan_without_pose_is_dropped_after_the_timeout(ros) -> None:
    rig = Rig(ros, {"pending_timeout_s": 0.2})
    rig.scan.publish(rig.os1_cloud(T0, with_time=False))
    assert ros.wait_for(lambda: rig.node._diag.drops.get("pose_timeout", 0) == 1, 5.0)
    assert not rig.node._pending and rig.node.step.mapper.last_stamp_ns is None


def test_bad_clouds_are_dropped_and_the_node_keeps_working(ros) -> None:
    rig = Rig(ros)
    no_xyz = np.zeros(100, dtype=np.dtype({"names": ["intensity"], "formats": ["<f4"]}))
    # one at a time: the subscription keeps only the latest message
    rig.scan.publish(array_to_cloud(no_xyz, make_header("os_sensor", T0)))
    assert ros.wait_for(lambda: rig.node._diag.drops.get("bad_cloud") == 1)
    rig.scan.publish(xyz_to_cloud(np.full((50, 3), np.nan, np.float32), make_header("os_sensor", T0 + MS)))
    assert ros.wait_for(lambda: rig.node._diag.drops.get("empty_cloud") == 1)
    bad = rig.os1_cloud(T0 + 2 * MS)
    bad.data = bytes(bad.data)[:-48]  # truncated
    rig.scan.publish(bad)
    assert ros.wait_for(lambda: rig.node._diag.drops.get("bad_cloud") == 2)
    t = T0 + 100 * MS
    rig.odometry(t - 10 * MS)
    rig.odometry(t + 120 * MS)
    unknown = rig.os1_cloud(t - 5 * MS)
    unknown.header.frame_id = "velodyne"  # not a frame of the robot preset
    rig.scan.publish(unknown)
    assert ros.wait_for(lambda: rig.node._diag.drops.get("FrameLookupError") == 1)
    rig.scan.publish(rig.os1_cloud(t))
    assert ros.wait_for(lambda: t in rig.stamps(rig.esdf), 10.0)
    assert rig.stamps(rig.esdf) == [t]  # nothing was published for the bad clouds


def test_time_going_backwards_resets_the_map(ros) -> None:
    rig = Rig(ros)
    t1 = T0 + 10_000 * MS
    rig.odometry(t1 - 10 * MS)
    rig.odometry(t1 + 120 * MS)
    rig.scan.publish(rig.os1_cloud(t1))
    assert ros.wait_for(lambda: t1 in rig.stamps(rig.esdf), 10.0)
    t2 = T0  # a bag loop: 10 s earlier; odometry goes on at its rate, so the new timeline shows
    for dt in (-10, 50, 120):
        rig.odometry(t2 + dt * MS)
    # the three samples confirm the new timeline; a scan that overtook them on its own topic would
    # find only the old one and be dropped as older than it (a flake seen once), so wait for the reset
    assert ros.wait_for(lambda: rig.node._tf.resets >= 1, 10.0)
    rig.scan.publish(rig.os1_cloud(t2))
    assert ros.wait_for(lambda: t2 in rig.stamps(rig.esdf), 10.0)
    assert rig.node.step.mapper.last_stamp_ns == t2
    assert rig.node._tf.resets >= 1


def test_no_subscriber_no_esdf(ros) -> None:
    rig = Rig(ros, subscribe=False)
    t = T0
    rig.odometry(t - 10 * MS)
    rig.odometry(t + 120 * MS)
    rig.scan.publish(rig.os1_cloud(t))
    assert ros.wait_for(lambda: "time/total median [ms]" in rig.node._diag.summary(), 10.0)
    assert rig.node.step.mapper.last_stamp_ns == t
    summary = rig.node._diag.summary()
    assert "time/esdf median [ms]" not in summary and "rate/esdf [Hz]" not in summary


def test_bad_parameters_fail_at_start_up(ros) -> None:
    with pytest.raises(ParameterError, match="esdf.resolution"):
        ros.make(LidarEsdfNode, {"esdf.resolution": -0.05})
    with pytest.raises(ParameterError, match="robot"):
        ros.make(LidarEsdfNode, {"robot": "no_such_robot"})
