"""Fuzzing (hypothesis) of every converter and every node input callback (issue #20): random field
layouts, lengths, steps, encodings, NaN/Inf and sizes up to the wire types' limits (uint32 widths
with a few bytes of data: "huge" messages that must be refused before anything is allocated).
A converter returns or raises ConversionError; a node callback never lets an exception out.
Bounded: a few dozen examples per property, so the module runs in well under a minute."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped, Twist
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2, PointField

from splatblox_ros.convert import ConversionError
from splatblox_ros.convert.camera_info import camera_from_info
from splatblox_ros.convert.esdf import esdf_from_cloud
from splatblox_ros.convert.geometry import (
    odometry_from_transform,
    transform_from_odometry,
    transform_from_pose,
    twist_from_odometry,
)
from splatblox_ros.convert.image import compressed_to_rgb, image_to_array, rgb_from_image
from splatblox_ros.convert.image import compressed_to_rgb as dec_c
from splatblox_ros.convert.image import rgb_from_image as dec_i
from splatblox_ros.convert.navigation import (
    cmd_from_twist,
    goal_from_pose_stamped,
    poses_from_path,
    twist_from_odometry_msg,
)
from splatblox_ros.convert.occupancy import costmap_to_occupancy, occupancy_to_grid
from splatblox_ros.convert.pointcloud import cloud_fields, cloud_to_array, xyz_from_cloud, xyz_to_cloud
from splatblox_ros.convert.time import make_header
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.transforms import pose2d

pytestmark = pytest.mark.ros
FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                       HealthCheck.function_scoped_fixture])
U32 = 2**32 - 1
floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64), st.sampled_from([0.0, 1.0, -1.0, 1e30]))
finite_small = st.floats(-50, 50, allow_nan=False)
sizes = st.one_of(st.integers(0, 64), st.sampled_from([U32, 2**31, 65536, 100_000]))
stamps = st.integers(0, 2**31 - 1)


@st.composite
def clouds(draw) -> PointCloud2:
    """PointCloud2: consistent x/y/z(/distance/t) clouds with NaN/Inf, or arbitrary layouts and sizes."""
    msg = PointCloud2()
    msg.header = make_header(draw(st.sampled_from(["odom", "os_sensor", "", "lidar_link", "nowhere"])), draw(stamps))
    if draw(st.booleans()):  # well-formed layout, wild values
        names = draw(st.sampled_from([["x", "y", "z"], ["x", "y", "z", "distance"], ["x", "y", "z", "t"], ["x", "y"]]))
        w, h = draw(st.integers(0, 40)), draw(st.integers(0, 3))
        pad = draw(st.sampled_from([0, 4]))
        step = 4 * len(names) + pad
        msg.fields = [PointField(name=n, offset=4 * i, datatype=PointField.UINT32 if n == "t" else PointField.FLOAT32, count=1)
                      for i, n in enumerate(names)]
        vals = draw(st.lists(floats, min_size=w * h * (step // 4), max_size=w * h * (step // 4)))
        msg.width, msg.height, msg.point_step, msg.row_step = w, h, step, w * step
        msg.data = np.asarray(vals, dtype=np.float64).astype(np.float32).tobytes()
    else:  # anything the wire types allow
        n_fields = draw(st.integers(0, 5))
        msg.fields = [PointField(name=draw(st.sampled_from(["x", "y", "z", "t", "distance", "rgb", ""])),
                                 offset=draw(st.integers(0, 80)), datatype=draw(st.integers(0, 255)),
                                 count=draw(st.sampled_from([0, 1, 3, U32]))) for _ in range(n_fields)]
        msg.width, msg.height = draw(sizes), draw(sizes)
        msg.point_step, msg.row_step = draw(sizes), draw(sizes)
        msg.data = draw(st.binary(max_size=256))
    msg.is_bigendian = draw(st.booleans())
    msg.is_dense = draw(st.booleans())
    return msg


@st.composite
def images(draw) -> Image:
    msg = Image()
    msg.header = make_header("camera_optical_frame", draw(stamps))
    msg.encoding = draw(st.sampled_from(["32FC1", "rgb8", "bgr8", "mono8", "rgba8", "bgra8", "16UC1", "yuv422", "", "8UC3"]))
    if draw(st.booleans()):
        h, w = draw(st.integers(0, 12)), draw(st.integers(0, 12))
        ch = {"32FC1": 4, "rgb8": 3, "bgr8": 3, "mono8": 1, "rgba8": 4, "bgra8": 4, "16UC1": 2}.get(msg.encoding, 3)
        msg.height, msg.width, msg.step = h, w, w * ch + draw(st.sampled_from([0, 0, 1, 4]))
        n = msg.step * h
        if msg.encoding == "32FC1" and draw(st.booleans()):
            msg.data = np.asarray(draw(st.lists(floats, min_size=n // 4, max_size=n // 4)), np.float32).tobytes() + bytes(n % 4)
        else:
            msg.data = draw(st.binary(min_size=n, max_size=n))
    else:
        msg.height, msg.width, msg.step = draw(sizes), draw(sizes), draw(sizes)
        msg.data = draw(st.binary(max_size=200))
    msg.is_bigendian = draw(st.integers(0, 1))
    return msg


@st.composite
def compressed(draw) -> CompressedImage:
    msg = CompressedImage()
    msg.header = make_header("camera_optical_frame", draw(stamps))
    msg.format = draw(st.sampled_from(["jpeg", "png", "rgb8; jpeg compressed bgr8", "", "tiff"]))
    if draw(st.booleans()):
        ok, buf = cv2.imencode(".png", np.zeros((draw(st.integers(1, 8)), draw(st.integers(1, 8)), 3), np.uint8))
        data = bytearray(buf.tobytes())
        for i in draw(st.lists(st.integers(0, len(data) - 1), max_size=4)):  # a few corrupted bytes
            data[i] ^= 0xFF
        msg.data = bytes(data)
    else:
        msg.data = draw(st.binary(max_size=200))
    return msg


@st.composite
def camera_infos(draw) -> CameraInfo:
    msg = CameraInfo()
    msg.header = make_header("camera_optical_frame", draw(stamps))
    msg.width, msg.height = draw(sizes), draw(sizes)
    msg.k = [draw(floats) for _ in range(9)] if draw(st.booleans()) else [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]
    msg.d = draw(st.lists(floats, max_size=14))
    msg.distortion_model = draw(st.sampled_from(["plumb_bob", "rational_polynomial", "equidistant", "", "fisheye"]))
    return msg


@st.composite
def occupancy(draw) -> OccupancyGrid:
    msg = OccupancyGrid()
    msg.header = make_header(draw(st.sampled_from(["odom", "map", ""])), draw(stamps))
    msg.info.resolution = draw(st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32), st.just(0.05)))
    msg.info.width, msg.info.height = (draw(sizes), draw(sizes)) if draw(st.booleans()) else (draw(st.integers(0, 30)),) * 2
    msg.info.origin.position.x = draw(floats)
    msg.info.origin.orientation.w = draw(st.sampled_from([1.0, 0.0, math.nan, 0.7]))
    n = msg.info.width * msg.info.height
    exact = n <= 900 and draw(st.booleans())
    msg.data = draw(st.lists(st.integers(-128, 127), min_size=n if exact else 0, max_size=n if exact else 40))
    return msg


def _pose(draw, msg_pose):
    msg_pose.position.x, msg_pose.position.y, msg_pose.position.z = draw(floats), draw(finite_small), draw(floats)
    q = [draw(st.one_of(floats, finite_small)) for _ in range(4)]
    if draw(st.booleans()):
        n = math.sqrt(sum(x * x for x in q)) if all(math.isfinite(x) for x in q) else 0.0
        q = [x / n for x in q] if n > 1e-6 else [0.0, 0.0, 0.0, 1.0]
    msg_pose.orientation.x, msg_pose.orientation.y, msg_pose.orientation.z, msg_pose.orientation.w = q


@st.composite
def odometries(draw) -> Odometry:
    msg = Odometry()
    msg.header = make_header(draw(st.sampled_from(["odom", "", "map"])), draw(stamps))
    msg.child_frame_id = draw(st.sampled_from(["base_link", "lidar_link", ""]))
    _pose(draw, msg.pose.pose)
    msg.twist.twist.linear.x, msg.twist.twist.angular.z = draw(floats), draw(floats)
    return msg


@st.composite
def goals(draw) -> PoseStamped:
    msg = PoseStamped()
    msg.header = make_header(draw(st.sampled_from(["odom", "base_link", "", "nowhere"])), draw(stamps))
    _pose(draw, msg.pose)
    return msg


@st.composite
def paths(draw) -> Path:
    msg = Path()
    msg.header = make_header(draw(st.sampled_from(["odom", "base_link", "", "nowhere"])), draw(stamps))
    msg.poses = [draw(goals()) for _ in range(draw(st.integers(0, 4)))]
    return msg


@st.composite
def twists(draw) -> Twist:
    msg = Twist()
    msg.linear.x, msg.linear.y, msg.angular.z = draw(floats), draw(floats), draw(floats)
    return msg


def _converts_or_conversion_error(fn, msg) -> None:
    try:
        fn(msg)
    except ConversionError:
        pass


# ------------------------------------------------------------------------------------ converters
@FUZZ
@given(clouds())
def test_cloud_converters(msg):
    for fn in (cloud_fields, cloud_to_array, xyz_from_cloud, lambda m: xyz_from_cloud(m, skip_nans=False),
               lambda m: cloud_to_array(m, skip_nans=True), esdf_from_cloud):
        _converts_or_conversion_error(fn, msg)


@FUZZ
@given(images())
def test_image_converters(msg):
    for fn in (image_to_array, rgb_from_image):
        _converts_or_conversion_error(fn, msg)


@FUZZ
@given(compressed())
def test_compressed_image_converter(msg):
    _converts_or_conversion_error(compressed_to_rgb, msg)


@FUZZ
@given(camera_infos())
def test_camera_info_converter(msg):
    _converts_or_conversion_error(camera_from_info, msg)


@FUZZ
@given(occupancy())
def test_occupancy_converter(msg):
    _converts_or_conversion_error(occupancy_to_grid, msg)


@FUZZ
@given(odometries(), goals(), paths(), twists())
def test_geometry_and_navigation_converters(odom, goal, path, twist):
    for fn, m in ((transform_from_odometry, odom), (twist_from_odometry, odom), (twist_from_odometry_msg, odom),
                  (lambda g: transform_from_pose(g.pose), goal), (goal_from_pose_stamped, goal), (poses_from_path, path),
                  (cmd_from_twist, twist)):
        _converts_or_conversion_error(fn, m)


# ------------------------------------------------------------------------------------ node callbacks
@pytest.fixture(scope="module")
def nodes():
    """One of each node in a context of its own, not spun: the test calls the callbacks itself (so
    no executor thread races it), timers included."""

    from splatblox_ros.nodes.esdf_fusion import EsdfFusionNode  # noqa: PLC0415 - the node modules (torch, transformers) only for the node test
    from splatblox_ros.nodes.gsplat_mapper import GSplatMapperNode  # noqa: PLC0415 - the node modules (torch, transformers) only for the node test
    from splatblox_ros.nodes.lidar_esdf import LidarEsdfNode  # noqa: PLC0415 - the node modules (torch, transformers) only for the node test
    from splatblox_ros.nodes.mppi_follower import MppiFollowerNode  # noqa: PLC0415 - the node modules (torch, transformers) only for the node test
    from splatblox_ros.nodes.segmentation import SegmentationNode  # noqa: PLC0415 - the node modules (torch, transformers) only for the node test

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    small = {"lidar_esdf": {"esdf.size_x": 10.0, "esdf.size_y": 10.0}, "mppi_follower": {"batch_size": 32},
             "esdf_fusion": {"fusion.window_size": 8.0}}  # the smallest that covers F
    built = {}
    for cls in (EsdfFusionNode, LidarEsdfNode, GSplatMapperNode, MppiFollowerNode, SegmentationNode):
        params = [Parameter(k, value=v) for k, v in small.get(cls.NODE_NAME, {}).items()]
        built[cls.NODE_NAME] = cls(context=ctx, parameter_overrides=params)
    yield built
    for n in built.values():
        n.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _odometry_feed(node, stamp_ns):
    """A valid odometry sample so that callbacks get past the pose lookup sometimes."""

    node._tf._on_odometry(odometry_from_transform(pose2d(0, 0, 0), make_header("odom", stamp_ns), "base_link"))


@FUZZ
@given(clouds(), st.booleans())
def test_esdf_fusion_callbacks(nodes, msg, with_pose):
    node = nodes["esdf_fusion"]
    if with_pose:
        _odometry_feed(node, msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    node._on_gsplat(msg)
    node._on_lidar(msg)
    node._pending.poll()


@FUZZ
@given(clouds(), st.booleans())
def test_lidar_esdf_callbacks(nodes, msg, with_pose):
    node = nodes["lidar_esdf"]
    if with_pose:
        _odometry_feed(node, msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    node._on_points(msg)
    node._pending.poll()


@FUZZ
@given(clouds(), images(), camera_infos())
def test_gsplat_mapper_callbacks(nodes, cloud, image, info):
    node = nodes["gsplat_mapper"]
    node._on_info(info)
    node._on_points(cloud)
    node._on_cost(image)
    node._on_timer()


@FUZZ
@given(occupancy(), goals(), paths(), odometries())
def test_mppi_follower_callbacks(nodes, costmap, goal, path, odom):
    node = nodes["mppi_follower"]
    node._tf._on_odometry(odom)
    node._on_odometry(odom)
    node._on_costmap(costmap)
    node._on_goal(goal)
    node._on_waypoints(path)
    node._on_timer()


@FUZZ
@given(images(), compressed())
def test_segmentation_callbacks(nodes, image, comp):
    node = nodes["segmentation"]
    node._on_image(image, "raw", dec_i)  # the first frame fixes the transport to "raw" ...
    node._on_image(comp, node._using, dec_c)  # ... so the compressed decoder is fed under its name


@FUZZ
@given(odometries())
def test_odometry_callback_of_every_node(nodes, msg):
    for name in ("esdf_fusion", "lidar_esdf", "gsplat_mapper", "mppi_follower"):
        nodes[name]._tf._on_odometry(msg)


# ------------------------------------------------------------------------------------ what the fuzzer found
def test_found_an_empty_cloud_with_skip_nans_is_empty_not_a_value_error():
    msg = xyz_to_cloud(np.zeros((0, 3), np.float32), make_header("odom", 0))
    assert cloud_to_array(msg, skip_nans=True).shape == (0,)


@pytest.mark.parametrize("field, value", [("resolution", math.inf), ("resolution", 1e30), ("x", math.nan), ("x", 1e300)])
def test_found_an_absurd_occupancy_grid_is_refused(field, value):
    # an infinite or 1e30 m cell size reached the follower's global costmap (a 876 TiB allocation)

    msg = costmap_to_occupancy(Grid2D.centred((0.0, 0.0), 2.0, 2.0, 0.1, fill=0, dtype=np.uint8), make_header("odom", 0))
    if field == "resolution":
        msg.info.resolution = value
    else:
        msg.info.origin.position.x = value
    with pytest.raises(ConversionError, match="resolution|origin"):
        occupancy_to_grid(msg)


def test_found_a_cloud_already_in_odom_waits_for_the_robot_pose(nodes):
    # it needed no pose to integrate, but its publish window did: ExtrapolationError escaped the callback

    node = nodes["lidar_esdf"]
    node._tf.reset("test: a fresh timeline")
    pts = np.array([[2.0, 0.0, 0.5], [2.0, 0.1, 0.6]], np.float32)
    node._on_points(xyz_to_cloud(pts, make_header("odom", 5_000_000_000)))
    assert node._pending and node._pending.items[-1].stamp_ns == 5_000_000_000
    node._pending.clear()
