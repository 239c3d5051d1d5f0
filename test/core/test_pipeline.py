"""One pipeline (issue #21): one simulator frame through the graph's nodes, navbench's method and
``splatblox-frame`` gives the same fused ESDF and costmap, bit for bit.

The frame: the first LiDAR scan and camera image of a simulator scenario, with the robot base as
``odom`` (``splatblox-frame``'s convention for one offline frame), segmented by the shipped
(colour) backend. The configuration: the package's ``config/*.yaml`` copied, with the GSplat
optimisation fixed to a few iterations (no wall-clock budget, so every path runs the same ones).

- graph: the ``lidar_esdf``, ``gsplat_mapper`` and ``esdf_fusion`` nodes built from those params
  files; the LiDAR ESDF as the lidar_esdf node publishes it for a scan and odometry sent to it
  (over loopback DDS), the GSplat ESDF from the gsplat_mapper node's mapper (``node.mapper``) on
  the scan as the node puts it in odom (``scan_in_odom``), through the wire format, the fusion
  node's own step (``node.step``).
- navbench: ``make_method("ours_all")`` on the same config folder, its stage functions called directly.
- frame tool: ``run_frame`` with ``load_pipeline_config`` of the same params files.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import yaml

from splatblox_ros.core.costmap import InflationConfig, costmap_from_esdf, costs_from_distance
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.pipeline import FusionStep, LocalMapConfig, LocalMapPipeline, scan_in_odom
from splatblox_ros.core.robot import config_dir, load_robot
from splatblox_ros.core.transforms import invert

NODES = ("lidar_esdf", "gsplat_mapper", "esdf_fusion", "segmentation")


def _equal(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")


def test_costmap_from_esdf_is_the_nav2_costs_on_the_same_lattice():
    rng = np.random.default_rng(3)
    d = rng.uniform(-0.5, 1.5, (40, 30)).astype(np.float32)
    d[rng.random(d.shape) < 0.1] = np.nan
    esdf = Grid2D(d, (1.025, -2.975), 0.05, 0.4)
    cfg = InflationConfig(0.8, 0.3, 3.0)
    cm = costmap_from_esdf(esdf, cfg)
    assert _equal(cm.data, costs_from_distance(d, cfg)) and cm.data.dtype == np.uint8
    assert (cm.origin, cm.resolution, cm.z) == (esdf.origin, esdf.resolution, esdf.z)


def test_local_map_builds_each_step_on_first_use():
    pipe = LocalMapPipeline(LocalMapConfig(), robot_height=0.6)
    assert "traversability" not in vars(pipe)  # a LiDAR-only user never builds the cost volume
    assert pipe.lidar is pipe.lidar and pipe.lidar.publish_size == 20.0
    with pytest.raises(ValueError, match="lidar_publish_size"):
        LocalMapConfig(lidar_publish_size=-1.0)


@pytest.fixture(scope="module")
def shipped_dir(tmp_path_factory):
    """config/*.yaml with the GSplat optimisation fixed to 2 iterations and no wall-clock budget."""
    d = tmp_path_factory.mktemp("config")
    for f in config_dir().glob("*.yaml"):
        shutil.copy(f, d / f.name)
    shutil.copytree(config_dir() / "robots", d / "robots")
    p = d / "gsplat_mapper.yaml"
    doc = yaml.safe_load(p.read_text())
    doc["gsplat_mapper"]["ros__parameters"].update({"gsplat.max_iterations": 2, "gsplat.update_budget_s": 3600.0})
    p.write_text(yaml.safe_dump(doc))
    merged = {}
    for node in NODES:
        merged.update(yaml.safe_load((d / f"{node}.yaml").read_text()))
    (d / "all_nodes.yaml").write_text(yaml.safe_dump(merged))
    return d


@pytest.fixture(scope="module")
def sim_frame():
    """(scan points [N, 3] float32 lidar frame, rgb [H, W, 3] uint8) of the first S1 tick."""
    from splatblox_ros.navbench.runner import scan_points
    from splatblox_ros.sim.runner import CameraEvent, LidarEvent, SimConfig, Simulator

    sim = Simulator(SimConfig(scenario="S1", seed=0, lidar_columns=1024))
    events = sim.sense()
    scan = next(e.scan for e in events if isinstance(e, LidarEvent))
    rgb = next(e.frame.rgb for e in events if isinstance(e, CameraEvent))
    return scan_points(scan), rgb


def _poses(robot):
    """odom = the robot base at the frame's time, as splatblox-frame has it."""
    T_odom_base = np.eye(4)
    T_odom_lidar = robot.T_base_lidar
    T_cam_lidar = invert(robot.T_base_camera) @ robot.T_base_lidar
    T_odom_cam = T_odom_lidar @ invert(T_cam_lidar)  # run_frame's
    return T_odom_base, T_odom_lidar, T_cam_lidar, T_odom_cam


def _navbench(shipped_dir, robot, points, rgb):
    from splatblox_ros.navbench.config import BenchConfig, MethodConfig
    from splatblox_ros.navbench.methods import make_method

    m = make_method("ours_all", robot, BenchConfig(method=MethodConfig(config_dir=str(shipped_dir))))
    T_odom_base, T_odom_lidar, _, T_odom_cam = _poses(robot)
    esdf, T = m._integrate(0, (points, T_odom_lidar, T_odom_base))
    m._gsplat_esdf = m._map(0, (lambda: rgb, T_odom_cam, (0, scan_in_odom(points, T_odom_lidar), T_odom_base)))
    m._gsplat_stamp = 0
    costmap = m._fuse(0, (esdf, T))
    return m, m.fused, costmap


def _frame_tool(shipped_dir, robot, camera, points, cost, confidence):
    from splatblox_ros.datasets.calib import FrameCalib
    from splatblox_ros.datasets.frame import load_pipeline_config, run_frame

    _, _, T_cam_lidar, _ = _poses(robot)
    calib = FrameCalib(camera, T_cam_lidar, robot.T_base_lidar, None)
    cfg = load_pipeline_config(shipped_dir / "all_nodes.yaml", inscribed_radius=robot.inscribed_radius,
                               front_region=robot.front_region)
    return run_frame(points, cost, calib, robot, cfg, confidence_image=confidence)


def _graph(ros, shipped_dir, robot, camera, points, cost, confidence):
    """The three nodes' own objects, built from the params files; messages in the wire formats."""
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2

    from splatblox_ros.convert.esdf import esdf_from_cloud, esdf_to_cloud
    from splatblox_ros.convert.geometry import odometry_from_transform
    from splatblox_ros.convert.pointcloud import xyz_from_cloud, xyz_to_cloud
    from splatblox_ros.convert.time import make_header
    from splatblox_ros.core.pipeline import LidarStep
    from splatblox_ros.core.traversability.pipeline import TraversabilityMapper
    from splatblox_ros.nodes.esdf_fusion import EsdfFusionNode
    from splatblox_ros.nodes.gsplat_mapper import GSplatMapperNode
    from splatblox_ros.nodes.lidar_esdf import LidarEsdfNode
    from splatblox_ros.ros.qos import MAP_QOS, ODOMETRY_QOS, SENSOR_PUB_QOS

    def params(node):
        return ["--ros-args", "--params-file", str(shipped_dir / f"{node}.yaml")]

    T_odom_base, T_odom_lidar, _, T_odom_cam = _poses(robot)
    header = make_header("odom", 0)
    cloud = xyz_to_cloud(points, make_header(robot.frame("lidar"), 0))
    scan = xyz_from_cloud(cloud)  # what the gsplat_mapper node reads off the wire
    # lidar_esdf: the scan and the odometry (the base at odom's origin) in, its ESDF window out
    lidar_node = ros.make(LidarEsdfNode, cli_args=params("lidar_esdf"))
    assert isinstance(lidar_node.step, LidarStep)
    got = ros.subscribe(PointCloud2, "/lidar_esdf/esdf", MAP_QOS)
    pub_odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
    pub_scan = ros.publisher(PointCloud2, "/ouster/points", SENSOR_PUB_QOS)
    assert ros.wait_for_subscribers(pub_odom) and ros.wait_for_subscribers(pub_scan)
    assert ros.wait_for(lambda: lidar_node._pub_esdf.get_subscription_count() > 0)
    pub_odom.publish(odometry_from_transform(T_odom_base, header, robot.frame("base")))
    pub_scan.publish(cloud)  # should it overtake the odometry, it waits for it (ros.pending)
    assert ros.wait_for(lambda: got, timeout=20.0), f"lidar_esdf published nothing: {dict(lidar_node._diag.drops)}"
    lidar = esdf_from_cloud(got[-1][1])
    # gsplat_mapper: its mapper on the (scan, cost image) pair, its ESDF through the wire format
    gs_node = ros.make(GSplatMapperNode, cli_args=params("gsplat_mapper"))
    assert isinstance(gs_node.mapper, TraversabilityMapper)
    up = gs_node.mapper.update(scan_in_odom(scan, T_odom_lidar), 0, T_odom_base, cost, camera, T_odom_cam,
                               confidence_image=confidence)
    gsplat = esdf_from_cloud(esdf_to_cloud(up.grids.esdf, header))
    # esdf_fusion: the node's step
    fusion_node = ros.make(EsdfFusionNode, cli_args=params("esdf_fusion"))
    assert isinstance(fusion_node.step, FusionStep)
    return fusion_node.step(lidar, 0, gsplat, 0, T_odom_base)


@pytest.mark.ros
def test_one_sim_frame_gives_the_same_fused_esdf_and_costmap_on_all_three_paths(ros, shipped_dir, sim_frame):
    from splatblox_ros.core.costmap import occupancy_from_costs
    from splatblox_ros.datasets.frame import segment

    points, rgb = sim_frame
    robot = load_robot("ghost")
    method, nb_fused, nb_costmap = _navbench(shipped_dir, robot, points, rgb)
    camera = method.camera
    assert rgb.shape[:2] == (camera.height, camera.width)
    cost, confidence = segment(rgb, method.shipped.segmentation)
    frame = _frame_tool(shipped_dir, robot, camera, points, cost, confidence)
    graph = _graph(ros, shipped_dir, robot, camera, points, cost, confidence)

    fused = {"graph": graph.fusion, "navbench": nb_fused, "frame": frame.fusion}
    costs = {"graph": graph.costmap.data, "navbench": nb_costmap.data, "frame": frame.costs_nav2}
    ref = fused["graph"]
    # a frame with content: the GSplat ESDF is used in F, there are obstacles and free cells
    assert ref.gsplat_used and ref.stats["front_gsplat_fraction"] > 0.1, ref.stats
    assert np.any(ref.esdf.data <= 0) and np.any(ref.esdf.data > 1.0)
    for name in ("navbench", "frame"):
        g = fused[name].esdf
        assert (g.origin, g.resolution) == (ref.esdf.origin, ref.esdf.resolution), name
        assert np.float32(g.z) == np.float32(ref.esdf.z), name  # the wire carries the slice height as float32
        assert _equal(g.data, ref.esdf.data), f"{name}: fused ESDF differs from the graph's"
        assert _equal(fused[name].from_gsplat, ref.from_gsplat), name
        assert _equal(costs[name], costs["graph"]), f"{name}: costmap differs from the graph's"
    assert _equal(frame.costmap.data, occupancy_from_costs(costs["graph"]))  # costmap.npz: the published OccupancyGrid


class _Wire:
    """A publisher stand-in that always has a subscriber and keeps what was published."""

    def __init__(self) -> None:
        self.sent = []

    def get_subscription_count(self) -> int:
        return 1

    def publish(self, msg) -> None:
        self.sent.append(msg)


@pytest.mark.ros
def test_the_lidar_esdf_node_gives_its_step_the_scans_in_order_whether_or_not_they_wait_for_odometry(ros, sim_frame):
    # the node (not spun: the test plays the executor) on six scans, the odd ones sent before their
    # odometry (held by ros.pending, integrated when it lands); a LidarStep fed the same scans with
    # the node's poses must give the same published ESDFs and costmaps, bit for bit
    from rclpy.parameter import Parameter

    from splatblox_ros.convert.esdf import esdf_from_cloud, esdf_to_cloud
    from splatblox_ros.convert.geometry import odometry_from_transform
    from splatblox_ros.convert.occupancy import occupancy_to_grid
    from splatblox_ros.convert.pointcloud import xyz_from_cloud, xyz_to_cloud
    from splatblox_ros.convert.time import make_header
    from splatblox_ros.core.pipeline import LidarStep
    from splatblox_ros.core.transforms import pose2d
    from splatblox_ros.nodes.lidar_esdf import LidarEsdfNode

    points, _ = sim_frame
    params = {"esdf.size_x": 12.0, "esdf.size_y": 12.0, "publish_size": 8.0}
    node = LidarEsdfNode(context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    try:
        node._pub_esdf, node._pub_costmap = _Wire(), _Wire()
        lidar, base = node._tf.lidar_frame, node._tf.base_frame
        stamps = [1_000_000_000 + k * 100_000_000 for k in range(6)]
        rng = np.random.default_rng(7)
        clouds = []
        for k, t in enumerate(stamps):
            odom = odometry_from_transform(pose2d(0.3 * k, 0.05 * k, 0.1 * k), make_header("odom", t), base)
            jitter = rng.normal(0.0, 0.02, points.shape).astype(np.float32)  # a different scan each time
            cloud = xyz_to_cloud(points + jitter, make_header(lidar, t))
            clouds.append(cloud)
            if k % 2:
                node._on_points(cloud)
                assert len(node._pending) == 1 and not node._pub_esdf.sent[k:]
                node._tf._on_odometry(odom)  # the listener retries: integrated now
            else:
                node._tf._on_odometry(odom)
                node._on_points(cloud)
            assert len(node._pub_esdf.sent) == k + 1 and not node._pending, dict(node._diag.drops)
        assert not node._diag.drops, dict(node._diag.drops)
        ref = LidarStep(node.step.mapper.cfg, node._robot.height, 8.0, node.step.inflation)
        for k, (t, cloud) in enumerate(zip(stamps, clouds, strict=True)):
            T_odom_lidar = node._tf.lookup("odom", lidar, t)
            ref.integrate(xyz_from_cloud(cloud, skip_nans=False), T_odom_lidar, t)
            esdf = ref.esdf(node._tf.lookup("odom", base, t)[:2, 3])
            got, want = (esdf_from_cloud(m) for m in (node._pub_esdf.sent[k], esdf_to_cloud(esdf, make_header("odom", t))))
            assert got.origin == want.origin and _equal(got.data, want.data) and _equal(got.data, esdf.data), k
            assert _equal(occupancy_to_grid(node._pub_costmap.sent[k]).data,
                          occupancy_to_grid(_occupancy(ref.costmap(esdf))).data), k
    finally:
        node.destroy_node()


def _occupancy(grid):
    from splatblox_ros.convert.occupancy import costmap_to_occupancy
    from splatblox_ros.convert.time import make_header

    return costmap_to_occupancy(grid, make_header("odom", 0))


@pytest.mark.ros
def test_the_esdf_fusion_node_gives_its_step_each_lidar_esdf_whether_or_not_it_waits_for_odometry(ros):
    # the node (not spun) on four LiDAR ESDFs with a GSplat ESDF, the odd ones sent before their
    # odometry (held by ros.pending, fused when it lands): what it publishes is FusionStep's output
    # on the same grids with the node's poses, bit for bit
    from rclpy.parameter import Parameter

    from splatblox_ros.convert.esdf import esdf_from_cloud, esdf_to_cloud
    from splatblox_ros.convert.geometry import odometry_from_transform
    from splatblox_ros.convert.occupancy import occupancy_to_grid
    from splatblox_ros.convert.time import make_header
    from splatblox_ros.core.transforms import pose2d
    from splatblox_ros.nodes.esdf_fusion import EsdfFusionNode

    node = EsdfFusionNode(context=ros.context, parameter_overrides=[Parameter("fusion.window_size", value=10.0)])
    try:
        node._pub_esdf, node._pub_costmap = _Wire(), _Wire()
        rng = np.random.default_rng(11)

        def grid(cx):
            g = Grid2D.centred((cx, 0.0), 16.0, 16.0, 0.05)
            g.data[:] = rng.uniform(-0.3, 2.0, g.data.shape).astype(np.float32)
            g.data[rng.random(g.data.shape) < 0.05] = np.nan
            return esdf_to_cloud(g, make_header("odom", 0))

        stamps = [2_000_000_000 + k * 100_000_000 for k in range(4)]
        gs = grid(1.0)
        gs.header = make_header("odom", stamps[0])
        node._on_gsplat(gs)
        lidar_msgs = []
        for k, t in enumerate(stamps):
            odom = odometry_from_transform(pose2d(0.2 * k, -0.1 * k, 0.2 * k), make_header("odom", t), node._tf.base_frame)
            msg = grid(0.2 * k)
            msg.header = make_header("odom", t)
            lidar_msgs.append(msg)
            if k % 2:
                node._on_lidar(msg)
                assert len(node._pending) == 1
                node._tf._on_odometry(odom)
            else:
                node._tf._on_odometry(odom)
                node._on_lidar(msg)
            assert len(node._pub_esdf.sent) == k + 1 and not node._pending, dict(node._diag.drops)
        assert not node._diag.drops, dict(node._diag.drops)
        step = FusionStep(node.step.cfg, node.step.inflation)
        for k, (t, msg) in enumerate(zip(stamps, lidar_msgs, strict=True)):
            T_odom_base = node._tf.lookup("odom", node._tf.base_frame, t)
            want = step(esdf_from_cloud(msg), t, esdf_from_cloud(gs), stamps[0], T_odom_base)
            got = esdf_from_cloud(node._pub_esdf.sent[k])
            wire = esdf_from_cloud(esdf_to_cloud(want.fusion.esdf, make_header("odom", t)))
            assert got.origin == wire.origin and _equal(got.data, want.fusion.esdf.data), k
            assert _equal(occupancy_to_grid(node._pub_costmap.sent[k]).data,
                          occupancy_to_grid(_occupancy(want.costmap)).data), k
        assert want.fusion.gsplat_used  # the GSplat ESDF took part
    finally:
        node.destroy_node()


@pytest.mark.ros
def test_the_gsplat_mapper_node_gives_its_mapper_each_pair_whether_or_not_it_waits_for_odometry(ros, sim_frame):
    # the node (not spun, the projected backend) on three (scan, cost image) pairs, the second sent
    # before its odometry (held by ros.pending, updated on the timer tick after it lands): each
    # published ESDF is what a second node's mapper gives on the same inputs called directly
    from rclpy.parameter import Parameter

    from splatblox_ros.convert.camera_info import info_from_camera
    from splatblox_ros.convert.esdf import esdf_from_cloud, esdf_to_cloud
    from splatblox_ros.convert.geometry import odometry_from_transform
    from splatblox_ros.convert.image import array_to_image
    from splatblox_ros.convert.pointcloud import xyz_from_cloud, xyz_to_cloud
    from splatblox_ros.convert.time import make_header
    from splatblox_ros.core.transforms import pose2d
    from splatblox_ros.nodes.gsplat_mapper import GSplatMapperNode

    points, _ = sim_frame
    robot = load_robot("ghost")
    camera = robot.camera_model()
    params = [Parameter(k, value=v) for k, v in {"mapper.backend": "projected", "robot": "ghost"}.items()]
    node = GSplatMapperNode(context=ros.context, parameter_overrides=params)
    twin = GSplatMapperNode(context=ros.context, parameter_overrides=params)
    ref = twin.mapper
    try:
        node._pub_esdf = _Wire()
        rng = np.random.default_rng(5)
        lidar, base, cam = (robot.frame(f) for f in ("lidar", "base", "camera"))
        inputs = []
        for k in range(3):
            t = 3_000_000_000 + k * 100_000_000
            odom = odometry_from_transform(pose2d(0.1 * k, 0.0, 0.05 * k), make_header("odom", t), base)
            scan = xyz_to_cloud(points + rng.normal(0, 0.02, points.shape).astype(np.float32), make_header(lidar, t))
            cost = rng.uniform(0.0, 1.0, (camera.height, camera.width)).astype(np.float32)
            inputs.append((t, scan, cost))
            if k != 1:
                node._tf._on_odometry(odom)
            node._on_info(info_from_camera(camera, make_header(cam, t)))
            node._on_points(scan)
            node._on_cost(array_to_image(cost, "32FC1", make_header(cam, t)))
            node._on_timer()
            if k == 1:
                assert len(node._pending) == 1 and len(node._pub_esdf.sent) == 1
                node._tf._on_odometry(odom)  # deferred: no update inside the odometry callback
                assert len(node._pub_esdf.sent) == 1
                node._on_timer()
            assert len(node._pub_esdf.sent) == k + 1 and not node._pending, dict(node._diag.drops)
        assert not node._diag.drops, dict(node._diag.drops)
        for k, (t, scan, cost) in enumerate(inputs):
            look = lambda f, t=t: node._tf.lookup("odom", f, t)  # noqa: E731
            up = ref.update(scan_in_odom(xyz_from_cloud(scan), look(lidar)), t, look(base), cost, camera, look(cam))
            want = esdf_from_cloud(esdf_to_cloud(up.grids.esdf, make_header("odom", t)))
            got = esdf_from_cloud(node._pub_esdf.sent[k])
            assert got.origin == want.origin and _equal(got.data, want.data), k
        assert np.isfinite(got.data).any()
    finally:
        node.destroy_node()
        twin.destroy_node()
