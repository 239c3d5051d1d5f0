"""The esdf_fusion node over real DDS: ESDFs and odometry in, /fused_esdf and /fused_costmap out."""

from __future__ import annotations

import numpy as np
import pytest
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import PointCloud2

from splatblox_ros.convert.esdf import esdf_from_cloud, esdf_to_cloud
from splatblox_ros.convert.geometry import odometry_from_transform
from splatblox_ros.convert.occupancy import occupancy_to_grid
from splatblox_ros.convert.time import make_header, stamp_to_ns
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.transforms import pose2d
from splatblox_ros.nodes.esdf_fusion import EsdfFusionNode
from splatblox_ros.ros.params import ParameterError
from splatblox_ros.ros.qos import MAP_QOS, ODOMETRY_QOS

pytestmark = pytest.mark.ros


def _disc_esdf(centre, r, size=24.0, res=0.05):
    g = Grid2D.centred((0.0, 0.0), size, size, res)
    X, Y = g.cell_centres()
    g.data[:] = (np.hypot(X - centre[0], Y - centre[1]) - r).astype(np.float32)
    return g


def test_fuses_and_publishes_with_the_lidar_stamp(ros):
    ros.make(EsdfFusionNode, {"robot": "jackal", "fusion.window_size": 10.0})
    fused = ros.subscribe(PointCloud2, "/fused_esdf", MAP_QOS)
    costmap = ros.subscribe(OccupancyGrid, "/fused_costmap", MAP_QOS)
    pub_odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
    pub_lidar = ros.publisher(PointCloud2, "/lidar_esdf/esdf", MAP_QOS)
    pub_gs = ros.publisher(PointCloud2, "/gsplat/esdf", MAP_QOS)
    assert ros.wait_for_subscribers(pub_lidar) and ros.wait_for_subscribers(pub_odom) and ros.wait_for_subscribers(pub_gs)
    t0 = 5_000_000_000
    for k in range(20):
        pub_odom.publish(odometry_from_transform(pose2d(0.1 * k, 0.0, 0.0), make_header("odom", t0 + k * 100_000_000), "base_link"))
    lidar = _disc_esdf((2.0, 0.0), 0.4)  # LiDAR: grass ahead is an obstacle
    gs = _disc_esdf((50.0, 50.0), 0.1)  # GSplat: all free in front
    ros.wait_for(lambda: False, timeout=0.3)
    stamp = t0 + 10 * 100_000_000
    pub_gs.publish(esdf_to_cloud(gs, make_header("odom", stamp - 200_000_000)))
    ros.wait_for(lambda: False, timeout=0.3)
    pub_lidar.publish(esdf_to_cloud(lidar, make_header("odom", stamp)))
    assert ros.wait_for(lambda: fused and costmap, timeout=10.0), "no fused output"
    msg = fused[-1][1]
    assert msg.header.frame_id == "odom" and stamp_to_ns(msg.header.stamp) == stamp
    g = esdf_from_cloud(msg)
    assert g.shape == (200, 200)
    assert float(g.sample(np.array([[2.0, 0.0]]))[0]) > 0  # in front: GSplat says free
    cm = occupancy_to_grid(costmap[-1][1])
    assert costmap[-1][1].header.frame_id == "odom"
    assert cm.data[cm.index_of(np.array([[2.0, 0.0]]))[0][0], cm.index_of(np.array([[2.0, 0.0]]))[1][0]] < 99
    # behind the robot (outside F) the LiDAR obstacle stays lethal: send one there
    pub_lidar.publish(esdf_to_cloud(_disc_esdf((-2.0, 0.0), 0.4), make_header("odom", stamp + 100_000_000)))
    assert ros.wait_for(lambda: len(fused) >= 2, timeout=10.0)
    g2 = esdf_from_cloud(fused[-1][1])
    assert float(g2.sample(np.array([[-2.0, 0.0]]))[0]) <= 0


def test_bad_messages_are_dropped_and_the_node_keeps_running(ros):
    node = ros.make(EsdfFusionNode)
    fused = ros.subscribe(PointCloud2, "/fused_esdf", MAP_QOS)
    pub_lidar = ros.publisher(PointCloud2, "/lidar_esdf/esdf", MAP_QOS)
    pub_odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
    assert ros.wait_for_subscribers(pub_lidar) and ros.wait_for_subscribers(pub_odom)
    bad = esdf_to_cloud(_disc_esdf((1, 1), 0.2), make_header("odom", 1_000_000_000))
    bad.data = bytes(32)
    pub_lidar.publish(bad)  # malformed
    # keep-last-1 maps: wait until it was taken before sending the next, or it may be replaced unread
    assert ros.wait_for(lambda: node._diag.drops.get("ConversionError", 0) >= 1, timeout=10.0), dict(node._diag.drops)
    pub_lidar.publish(esdf_to_cloud(_disc_esdf((1, 1), 0.2), make_header("odom", 1_000_000_000)))  # no pose yet
    assert ros.wait_for(lambda: sum(node._diag.drops.values()) >= 2, timeout=10.0), dict(node._diag.drops)
    for k in range(3):
        pub_odom.publish(odometry_from_transform(pose2d(0, 0, 0), make_header("odom", 1_000_000_000 + k * 100_000_000), "base_link"))
    ros.wait_for(lambda: len(node._tf.buffer) >= 3, timeout=5.0)
    pub_lidar.publish(esdf_to_cloud(_disc_esdf((1, 1), 0.2), make_header("odom", 1_100_000_000)))
    assert ros.wait_for(lambda: fused, timeout=10.0), dict(node._diag.drops)
    assert set(node._diag.drops) == {"ConversionError", "pose_timeout"}, dict(node._diag.drops)


def test_bad_parameter_fails_at_start_up_naming_it(ros):
    with pytest.raises(ParameterError, match="fusion.window_size"):
        ros.make(EsdfFusionNode, {"fusion.window_size": -3.0})
    with pytest.raises(ParameterError, match="robot"):
        ros.make(EsdfFusionNode, {"robot": "spot"})
