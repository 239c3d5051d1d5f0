"""SemanticKITTI scans 0-5: the ``semantickitti`` adapter's bag replayed over real DDS into the
``lidar_esdf`` node (robot preset = the bag's robot.yaml). For each labelled scan, the ESDF the
node publishes with that scan's stamp agrees with the labels: >= 95% of ground-class points in
non-obstacle cells, >= 90% of obstacle-class points within 10 m whose height above the local
ground lies in the obstacle band in (or next to) an obstacle cell."""

from __future__ import annotations

import io

import numpy as np
import pytest
from scipy import ndimage
from sensor_msgs.msg import PointCloud2

from splatblox_ros.bag.messages import deserialize
from splatblox_ros.bag.reader import read_bag
from splatblox_ros.convert.esdf import esdf_from_cloud
from splatblox_ros.convert.geometry import transform_from_odometry
from splatblox_ros.convert.pointcloud import cloud_to_array
from splatblox_ros.convert.time import stamp_to_ns
from splatblox_ros.core.esdf import LidarEsdfConfig, estimate_ground
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.transforms import apply
from splatblox_ros.datasets.semantickitti import GROUND_CLASSES, OBSTACLE_CLASSES
from splatblox_ros.nodes.lidar_esdf import LidarEsdfNode
from splatblox_ros.ros.qos import MAP_QOS
from splatblox_ros.tools.dataset_to_bag import TOPIC_ODOM, TOPIC_POINTS, main
from splatblox_ros.tools.replay import ReplayOptions, replay
from test.conftest import shared_data

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_semantickitti_bag_replayed_through_the_lidar_esdf_node(ros, tmp_path):
    seq = shared_data("semantickitti_seq00", "sequences", "00")
    bag = tmp_path / "bag"
    assert main(["semantickitti", str(seq), "-o", str(bag)]) == 0
    robot_yaml = str(bag / "robot.yaml")
    node = ros.make(LidarEsdfNode, {"robot": robot_yaml})
    esdf_box = ros.subscribe(PointCloud2, "/lidar_esdf/esdf", MAP_QOS)
    assert ros.wait_for(lambda: node._pub_esdf.get_subscription_count() > 0)
    # a scan every 2 s of wall time: the node (keep-latest input) integrates each one even on a loaded CPU
    stats = replay(bag, ReplayOptions(rate=0.05, wait_subscribers_s=5.0, delay_s=0.5, progress=False),
                   context=ros.context, stream=io.StringIO())
    assert stats.error is None and stats.published[TOPIC_POINTS] == 6

    scans, poses = {}, {}
    for topic, type_name, raw, stamp in read_bag(bag):
        if topic == TOPIC_POINTS:
            scans[stamp] = cloud_to_array(deserialize(raw, type_name))
        elif topic == TOPIC_ODOM:
            poses[stamp] = transform_from_odometry(deserialize(raw, type_name))
    labelled = [t for t, a in scans.items() if (a["label"] > 0).any()]
    assert len(labelled) == 3
    assert ros.wait_for(lambda: {stamp_to_ns(m.header.stamp) for _, m in esdf_box} >= set(labelled), 30.0), \
        f"ESDF stamps {sorted(stamp_to_ns(m.header.stamp) for _, m in esdf_box)}"
    esdf_at = {stamp_to_ns(m.header.stamp): m for _, m in esdf_box}

    robot = load_robot(robot_yaml)
    band = LidarEsdfConfig().for_robot(robot.height)
    ground_ok = ground_n = obst_ok = obst_n = 0
    for t in labelled:
        msg = esdf_at[t]
        assert msg.header.frame_id == "odom"
        grid = esdf_from_cloud(msg)
        obstacle = np.nan_to_num(grid.data, nan=1.0) <= 0.0
        near = ndimage.binary_dilation(obstacle, np.ones((3, 3), bool))
        arr = scans[t]
        T_odom_lidar = poses[t] @ robot.T_base_lidar
        p = apply(T_odom_lidar, np.column_stack([arr["x"], arr["y"], arr["z"]]).astype(np.float64))
        row, col, inside = grid.index_of(p[:, :2])
        g = np.isin(arr["label"], GROUND_CLASSES) & inside
        ground_ok += int((~obstacle[row[g], col[g]]).sum())
        ground_n += int(g.sum())
        ground = estimate_ground(p.astype(np.float32), Grid2D(np.zeros(grid.shape, np.float32), grid.origin, grid.resolution))
        h = p[:, 2] - ground.sample(p[:, :2])
        close = np.hypot(*(p[:, :2] - T_odom_lidar[:2, 3]).T) < 10.0
        o = (np.isin(arr["label"], OBSTACLE_CLASSES) & inside & close
             & (h >= band.min_obstacle_height) & (h <= band.max_obstacle_height))
        obst_ok += int(near[row[o], col[o]].sum())
        obst_n += int(o.sum())
    assert ground_n > 10000 and obst_n > 1000
    assert ground_ok / ground_n >= 0.95, f"ground points in free cells: {100 * ground_ok / ground_n:.1f}%"
    assert obst_ok / obst_n >= 0.90, f"obstacle points in/next to obstacle cells: {100 * obst_ok / obst_n:.1f}%"
