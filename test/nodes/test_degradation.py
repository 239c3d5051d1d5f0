"""The degradation ladder of issue #20 over real DDS, each step with its recovery:
camera lost -> GSplat stale -> fusion LiDAR-only within max_gsplat_age, said in /diagnostics;
LiDAR lost -> costmap stale -> follower zero velocity within costmap_timeout_s;
odometry lost -> every node that takes odometry says so; each recovers when its input returns."""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import PointCloud2

from splatblox_ros.convert.esdf import esdf_from_cloud, esdf_to_cloud
from splatblox_ros.convert.geometry import odometry_from_transform, pose_stamped
from splatblox_ros.convert.occupancy import costmap_to_occupancy
from splatblox_ros.convert.time import make_header
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.transforms import pose2d
from splatblox_ros.nodes.esdf_fusion import EsdfFusionNode
from splatblox_ros.nodes.gsplat_mapper import GSplatMapperNode
from splatblox_ros.nodes.lidar_esdf import LidarEsdfNode
from splatblox_ros.nodes.mppi_follower import GOAL_SUB_QOS, MppiFollowerNode
from splatblox_ros.ros.qos import MAP_QOS, ODOMETRY_QOS
from test.ros.reliability_log import record

pytestmark = pytest.mark.ros
MS = 1_000_000


def _message(box, name, after=0.0):
    for t, m in reversed(list(box)):
        if t <= after:
            break
        for st in m.status:
            if st.name == f"splatblox/{name}":
                return st.message
    return None


def _esdf(stamp_ns, free_ahead: bool):
    g = Grid2D.centred((0.0, 0.0), 24.0, 24.0, 0.05)
    X, Y = g.cell_centres()
    d = np.hypot(X - 2.0, Y) - 0.4  # an obstacle 2 m ahead
    g.data[:] = (np.maximum(d, 0.5) if free_ahead else d).astype(np.float32)
    return esdf_to_cloud(g, make_header("odom", stamp_ns))


class Clockwork:
    """Streams at their rates in wall time: odometry 20 Hz, LiDAR ESDF 10 Hz, GSplat ESDF 2 Hz."""

    def __init__(self, ros):
        self.ros = ros
        self.odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
        self.lidar = ros.publisher(PointCloud2, "/lidar_esdf/esdf", MAP_QOS)
        self.gsplat = ros.publisher(PointCloud2, "/gsplat/esdf", MAP_QOS)
        self.on = {"odom": True, "lidar": True, "gsplat": True}
        self.k = 0

    def run(self, seconds: float, until=None) -> float:
        """Play for ``seconds`` (or until ``until()``); returns the wall time it took."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            now = self.ros.probe.get_clock().now().nanoseconds
            if self.on["odom"]:
                self.odom.publish(odometry_from_transform(pose2d(0, 0, 0), make_header("odom", now), "base_link"))
            if self.on["lidar"] and self.k % 2 == 0:
                self.lidar.publish(_esdf(now - 20 * MS, free_ahead=False))
            if self.on["gsplat"] and self.k % 10 == 0:
                self.gsplat.publish(_esdf(now - 150 * MS, free_ahead=True))
            self.k += 1
            time.sleep(0.05)
            if until is not None and until():
                break
        return time.monotonic() - t0


def test_camera_lost_fusion_falls_back_to_lidar_within_max_gsplat_age_and_recovers(ros):
    node = ros.make(EsdfFusionNode, {"fusion.max_gsplat_age": 1.5})
    diag = ros.subscribe(DiagnosticArray, "/diagnostics", 10)
    fused = ros.subscribe(PointCloud2, "/fused_esdf", MAP_QOS)
    clk = Clockwork(ros)
    for p in (clk.odom, clk.lidar, clk.gsplat):
        assert ros.wait_for_subscribers(p)
    clk.run(6.0, until=lambda: (_message(diag, "esdf_fusion") or "").startswith("fusing GSplat"))
    assert (_message(diag, "esdf_fusion") or "").startswith("fusing GSplat"), _message(diag, "esdf_fusion")
    ahead = lambda: float(esdf_from_cloud(fused[-1][1]).sample(np.array([[2.0, 0.0]]))[0])  # noqa: E731
    # The fused cloud that the status describes may still be in transit when the (small) status
    # arrives: play on until it is here (a few ticks), then judge it.
    clk.run(2.0, until=lambda: bool(fused) and ahead() > 0)
    assert ahead() > 0  # the camera says free: the GSplat ESDF decides in front
    clk.on["gsplat"] = False  # camera lost: the mapper publishes nothing new
    t_lost = time.monotonic()
    took = clk.run(6.0, until=lambda: "LiDAR fallback" in (_message(diag, "esdf_fusion", t_lost) or ""))
    msg = _message(diag, "esdf_fusion", t_lost) or ""
    record("camera lost (no new GSplat ESDF)", "fusion LiDAR-only within max_gsplat_age (1.5 s), said in /diagnostics",
           f"after {took:.1f} s: '{msg}'", "LiDAR fallback" in msg and took < 1.5 + 0.15 + 1.0 + 0.5)
    assert "LiDAR fallback" in msg and "old" in msg, msg
    assert took < 1.5 + 0.15 + 1.0 + 0.5  # age limit + the last ESDF's own age + one /diagnostics period + slack
    clk.run(2.0, until=lambda: ahead() <= 0)  # the fused cloud after the status (see above)
    assert ahead() <= 0  # LiDAR decides: the obstacle is back
    clk.on["gsplat"] = True
    t_back = time.monotonic()
    took = clk.run(6.0, until=lambda: (_message(diag, "esdf_fusion", t_back) or "").startswith("fusing GSplat"))
    msg = _message(diag, "esdf_fusion", t_back) or ""
    record("camera returns", "fusion uses the GSplat ESDF again on its own", f"after {took:.1f} s: '{msg}'",
           msg.startswith("fusing GSplat"))
    clk.run(2.0, until=lambda: ahead() > 0)  # the fused cloud after the status (see above)
    assert msg.startswith("fusing GSplat") and ahead() > 0, msg
    assert node._diag.drops == {}


def test_the_mapper_says_when_the_camera_is_lost(ros):
    ros.make(GSplatMapperNode, {"camera_timeout_s": 0.5})
    diag = ros.subscribe(DiagnosticArray, "/diagnostics", 10)
    assert ros.wait_for(lambda: "no cost image for" in (_message(diag, "gsplat_mapper") or ""), 5.0), _message(diag, "gsplat_mapper")


def test_lidar_lost_the_follower_stops_within_its_costmap_timeout_and_recovers(ros):
    node = ros.make(MppiFollowerNode, {"robot": "ghost", "batch_size": 128, "costmap_timeout_s": 1.0})
    diag = ros.subscribe(DiagnosticArray, "/diagnostics", 10)
    cmds = ros.subscribe(Twist, "/cmd_vel", MAP_QOS)
    pub_map = ros.publisher(OccupancyGrid, "/fused_costmap", MAP_QOS)
    pub_odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
    pub_goal = ros.publisher(PoseStamped, "/goal_pose", GOAL_SUB_QOS)
    for p in (pub_map, pub_odom, pub_goal):
        assert ros.wait_for_subscribers(p)
    grid = Grid2D.centred((0.0, 0.0), 10.0, 10.0, 0.05, fill=0, dtype=np.uint8)
    state = {"map": True}
    clock = ros.probe.get_clock()

    def feed(until=None, seconds=5.0):
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < seconds:
            now = clock.now().nanoseconds
            pub_odom.publish(odometry_from_transform(pose2d(0, 0, 0), make_header("odom", now), "base_link"))
            if state["map"] and k % 2 == 0:
                pub_map.publish(costmap_to_occupancy(grid, make_header("odom", now)))
            k += 1
            time.sleep(0.05)
            if until is not None and until():
                break
        return time.monotonic() - t0

    moving = lambda after: any(abs(m.linear.x) + abs(m.linear.y) + abs(m.angular.z) > 1e-3  # noqa: E731
                               for t, m in list(cmds) if t > after)
    feed(seconds=0.5)
    pub_goal.publish(pose_stamped(pose2d(4.0, 0.0, 0.0), make_header("odom", clock.now().nanoseconds)))
    t0 = time.monotonic()
    feed(until=lambda: moving(t0) and node._ctrl.state == "following")
    assert moving(t0), "the follower never moved"
    state["map"] = False  # LiDAR lost: lidar_esdf and fusion publish nothing
    t_lost = time.monotonic()

    def stopped():
        recent = [m for t, m in list(cmds) if t > time.monotonic() - 0.2]
        return recent and all(m.linear.x == 0 and m.linear.y == 0 and m.angular.z == 0 for m in recent)
    took = feed(until=stopped)
    msg = _message(diag, "mppi_follower", t_lost) or ""
    ok = stopped() and took < 1.0 + 0.3
    record("LiDAR lost (no fused_costmap)", "follower zero velocity within costmap_timeout_s (1.0 s)",
           f"zero /cmd_vel after {took:.2f} s", ok)
    assert ok, (took, msg)
    assert ros.wait_for(lambda: "no fused_costmap" in (_message(diag, "mppi_follower", t_lost) or ""), 3.0)
    state["map"] = True
    t_back = time.monotonic()
    took = feed(until=lambda: moving(t_back + 0.1))
    record("LiDAR returns", "follower drives again on its own", f"moving after {took:.2f} s", moving(t_back + 0.1))
    assert moving(t_back + 0.1)


def test_odometry_lost_every_node_says_so_and_recovers(ros):
    names = ["lidar_esdf", "gsplat_mapper", "esdf_fusion", "mppi_follower"]
    ros.make(LidarEsdfNode, {"esdf.size_x": 10.0, "esdf.size_y": 10.0})
    ros.make(GSplatMapperNode)
    ros.make(EsdfFusionNode)
    ros.make(MppiFollowerNode, {"batch_size": 64})
    diag = ros.subscribe(DiagnosticArray, "/diagnostics", 50)
    pub_odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
    assert ros.wait_for_subscribers(pub_odom, count=5)  # the follower subscribes twice (pose, twist)
    clock = ros.probe.get_clock()

    def feed(seconds, until=None):
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            pub_odom.publish(odometry_from_transform(pose2d(0, 0, 0), make_header("odom", clock.now().nanoseconds), "base_link"))
            time.sleep(0.05)
            if until is not None and until():
                break
        return time.monotonic() - t0

    t_on = time.monotonic() + 1.2  # after the first status that can have seen odometry
    all_clear = lambda after: all(_message(diag, n, after) is not None and "odometry" not in _message(diag, n, after)  # noqa: E731
                                  for n in names)
    feed(8.0, until=lambda: all_clear(t_on))
    assert all_clear(t_on), {n: _message(diag, n, t_on) for n in names}
    t_lost = time.monotonic()
    all_lost = lambda: all("odometry lost" in (_message(diag, n, t_lost) or "") for n in names)  # noqa: E731
    ok = ros.wait_for(all_lost, 4.0)
    took = time.monotonic() - t_lost
    record("odometry lost", "every node that takes odometry says 'odometry lost' in /diagnostics (odometry_timeout_s 1 s)",
           f"all {len(names)} said so after {took:.1f} s", ok)
    assert ok, {n: _message(diag, n, t_lost) for n in names}
    t_back = time.monotonic() + 1.2
    took = feed(8.0, until=lambda: all_clear(t_back))
    record("odometry returns", "every node clears it on its own", f"all clear after {took:.1f} s", all_clear(t_back))
    assert all_clear(t_back), {n: _message(diag, n, t_back) for n in names}
