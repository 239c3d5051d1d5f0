"""ESDF slice writer/reader, OccupancyGrid builder/reader, pose conversions."""

from __future__ import annotations

import numpy as np
import pytest
from nav_msgs.msg import Odometry

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.esdf import esdf_from_cloud, esdf_to_cloud
from splatblox_ros.convert.geometry import (
    odometry_from_transform,
    pose_stamped,
    transform_from_odometry,
    transform_from_pose,
    transform_from_transform_stamped,
    transform_stamped_from_transform,
)
from splatblox_ros.convert.occupancy import costmap_to_occupancy, occupancy_to_grid
from splatblox_ros.convert.pointcloud import cloud_to_array
from splatblox_ros.convert.time import make_header, ns_to_stamp, stamp_to_ns
from splatblox_ros.core.costmap import InflationConfig, costs_from_distance, occupancy_from_costs
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.transforms import pose2d


def test_esdf_slice_format_and_round_trip():
    g = Grid2D.centred((12.3, -4.4), 8.0, 4.0, 0.05, z=0.3)
    g.data[:] = np.random.default_rng(0).normal(size=g.shape).astype(np.float32)
    g.data[3, 7] = np.nan
    msg = esdf_to_cloud(g, make_header("odom", 42))
    assert (msg.height, msg.width, msg.point_step) == (80, 160, 16)
    assert [f.name for f in msg.fields] == ["x", "y", "z", "distance"]
    pts = cloud_to_array(msg).reshape(80, 160)  # readable by any generic PointCloud2 reader
    assert abs(pts["x"][0, 1] - pts["x"][0, 0] - 0.05) < 1e-5 and abs(pts["y"][1, 0] - pts["y"][0, 0] - 0.05) < 1e-5
    back = esdf_from_cloud(msg)
    np.testing.assert_array_equal(back.data, g.data)
    assert back.resolution == 0.05 and abs(back.z - 0.3) < 1e-6
    np.testing.assert_allclose(back.origin, g.origin, atol=1e-5)


def test_esdf_reader_rejects_other_clouds():
    g = Grid2D.centred((0, 0), 1.0, 1.0, 0.1)
    msg = esdf_to_cloud(g, make_header("odom", 0))
    msg.fields = msg.fields[:3]
    with pytest.raises(ConversionError, match="x, y, z, distance"):
        esdf_from_cloud(msg)
    msg = esdf_to_cloud(g, make_header("odom", 0))
    msg.data = bytes(len(msg.data) - 16)
    with pytest.raises(ConversionError, match="bytes"):
        esdf_from_cloud(msg)


def test_occupancy_round_trip_keeps_the_cell_centres():
    d = np.linspace(-0.2, 2.0, 40 * 30, dtype=np.float32).reshape(30, 40)
    costs = costs_from_distance(d, InflationConfig())
    g = Grid2D(costs, (3.025, -1.975), 0.05)
    msg = costmap_to_occupancy(g, make_header("odom", 5))
    assert msg.info.origin.position.x == pytest.approx(3.0) and msg.info.origin.position.y == pytest.approx(-2.0)
    back = occupancy_to_grid(msg)
    np.testing.assert_array_equal(back.data, occupancy_from_costs(costs))
    assert back.origin == pytest.approx(g.origin)
    msg.data = bytes(10)
    with pytest.raises(ConversionError, match="data has 10 cells"):
        occupancy_to_grid(msg)


def test_pose_conversions_round_trip_and_reject_bad_quaternions():
    T = pose2d(1.0, -2.0, 2.5, 0.3)
    odom = odometry_from_transform(T, make_header("odom", 1), "base_link", twist=(0.5, 0, 0, 0, 0, 0.1))
    np.testing.assert_allclose(transform_from_odometry(odom), T, atol=1e-12)
    np.testing.assert_allclose(transform_from_transform_stamped(transform_stamped_from_transform(T, make_header("odom", 0), "b")), T, atol=1e-12)
    np.testing.assert_allclose(transform_from_pose(pose_stamped(T, make_header("odom", 0)).pose), T, atol=1e-12)
    bad = Odometry()
    bad.pose.pose.orientation.w = 0.0
    with pytest.raises(ConversionError, match="not a unit quaternion"):
        transform_from_odometry(bad)


def test_stamps():
    assert stamp_to_ns(ns_to_stamp(1_700_000_000_123_456_789)) == 1_700_000_000_123_456_789
    with pytest.raises(ValueError):
        ns_to_stamp(-1)


@pytest.mark.parametrize("resolution", [1e-19, 5e-4, 0.0, -0.05, 101.0])
def test_an_occupancy_grid_finer_than_a_millimetre_or_coarser_than_100_m_is_refused(resolution):
    """test_fuzz found a 1 x 1 costmap at 1e-19 m: the follower's footprint kernel for it could not
    be allocated and the error escaped the callback; the converter refuses it by name."""
    g = Grid2D(np.zeros((20, 20), np.uint8), (0.0, 0.0), 0.05)
    msg = costmap_to_occupancy(g, make_header("odom", 1))
    msg.info.resolution = resolution
    with pytest.raises(ConversionError, match="info.resolution"):
        occupancy_to_grid(msg)
    msg.info.resolution = 0.05
    assert occupancy_to_grid(msg).resolution == pytest.approx(0.05)
