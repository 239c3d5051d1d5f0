"""Time going backwards and bad odometry, over real DDS (issue #20): one late sample is dropped and
counted, a bag loop or a /clock jump resets every time-keyed state, bad odometry shows in
/diagnostics, and /diagnostics keeps coming while /clock is frozen."""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2

from splatblox_ros.convert.esdf import esdf_to_cloud
from splatblox_ros.convert.geometry import odometry_from_transform
from splatblox_ros.convert.time import make_header, ns_to_stamp
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.transforms import pose2d
from splatblox_ros.nodes.esdf_fusion import EsdfFusionNode
from splatblox_ros.ros.qos import CLOCK_QOS, MAP_QOS, ODOMETRY_QOS

pytestmark = pytest.mark.ros
S = 1_000_000_000


def _esdf(stamp_ns):
    g = Grid2D.centred((0.0, 0.0), 24.0, 24.0, 0.05)
    X, Y = g.cell_centres()
    g.data[:] = (np.hypot(X - 2.0, Y) - 0.4).astype(np.float32)
    return esdf_to_cloud(g, make_header("odom", stamp_ns))


def _values(box, node="esdf_fusion"):
    """The key/values of the newest /diagnostics status of ``node``."""
    for _, msg in reversed(box):
        for st in msg.status:
            if st.name == f"splatblox/{node}":
                return {kv.key: kv.value for kv in st.values}, st.message, st.level
    return None


class Rig:
    def __init__(self, ros, params=None):
        self.ros = ros
        self.node = ros.make(EsdfFusionNode, params or {})
        self.diag = ros.subscribe(DiagnosticArray, "/diagnostics", 10)
        self.odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
        self.lidar = ros.publisher(PointCloud2, "/lidar_esdf/esdf", MAP_QOS)
        self.gsplat = ros.publisher(PointCloud2, "/gsplat/esdf", MAP_QOS)
        for p in (self.odom, self.lidar, self.gsplat):
            assert ros.wait_for_subscribers(p)

    def odometry(self, stamp_ns, T=None):
        self.odom.publish(odometry_from_transform(pose2d(0, 0, 0) if T is None else T, make_header("odom", stamp_ns), "base_link"))

    def drops(self):
        v = _values(self.diag)
        return {} if v is None else v[0]


def test_one_late_odometry_sample_is_dropped_and_counted_not_a_reset(ros):
    rig = Rig(ros)
    for k in range(10):
        rig.odometry(100 * S + k * S // 10)
    assert ros.wait_for(lambda: len(rig.node._tf.buffer) == 10, 10.0)
    rig.odometry(0)  # one sample 100 s in the past (it cleared every buffer before #20)
    assert ros.wait_for(lambda: rig.node._tf.buffer.drops["out_of_order"] == 1, 10.0)
    assert len(rig.node._tf.buffer) == 10 and rig.node._tf.resets == 0
    assert ros.wait_for(lambda: rig.drops().get("dropped/odometry_out_of_order") == "1", 5.0), rig.drops()
    # the history still answers: a LiDAR ESDF inside it is fused
    fused = ros.subscribe(PointCloud2, "/fused_esdf", MAP_QOS)
    rig.lidar.publish(_esdf(100 * S + 5 * S // 10))
    assert ros.wait_for(lambda: fused, 10.0), dict(rig.node._diag.drops)


def test_bad_odometry_is_counted_in_diagnostics(ros):
    rig = Rig(ros)
    T = pose2d(0, 0, 0)
    T_nan = T.copy()
    T_nan[0, 3] = np.nan
    rig.odometry(S, T_nan)
    msg = odometry_from_transform(T, make_header("odom", 2 * S), "base_link")
    msg.pose.pose.orientation.w = 2.0  # not a unit quaternion
    rig.odom.publish(msg)
    assert ros.wait_for(lambda: rig.drops().get("dropped/odometry_bad_odometry") == "2", 10.0), rig.drops()
    assert len(rig.node._tf.buffer) == 0


def test_a_bag_loop_resets_the_fusion_state_and_the_old_gsplat_map_is_not_reused(ros):
    rig = Rig(ros)
    fused = ros.subscribe(PointCloud2, "/fused_esdf", MAP_QOS)
    for k in range(20):
        rig.odometry(10 * S + k * S // 10)
    assert ros.wait_for(lambda: len(rig.node._tf.buffer) == 20, 10.0)
    rig.gsplat.publish(_esdf(11 * S))
    assert ros.wait_for(lambda: rig.node._gsplat_stamp == 11 * S, 10.0)
    for k in range(5):  # the bag starts again at 1 s
        rig.odometry(1 * S + k * S // 10)
    assert ros.wait_for(lambda: rig.node._tf.resets == 1, 10.0)
    assert rig.node._gsplat is None and rig.node._gsplat_stamp is None
    rig.lidar.publish(_esdf(1 * S + 2 * S // 10))
    assert ros.wait_for(lambda: fused, 10.0), dict(rig.node._diag.drops)
    assert ros.wait_for(lambda: "no GSplat" in (_values(rig.diag) or ({}, ""))[1], 5.0)
    assert ros.wait_for(lambda: rig.drops().get("odometry/resets") == "1", 5.0)


def test_a_clock_jump_resets_and_diagnostics_run_on_wall_time(ros):
    rig = Rig(ros, {"use_sim_time": True})
    clock = ros.publisher(Clock, "/clock", CLOCK_QOS)
    assert ros.wait_for_subscribers(clock)
    clock.publish(Clock(clock=ns_to_stamp(50 * S)))
    assert ros.wait_for(lambda: rig.node.get_clock().now().nanoseconds == 50 * S, 10.0)
    for k in range(5):
        rig.odometry(50 * S + k * S // 10)
    rig.gsplat.publish(_esdf(50 * S))
    assert ros.wait_for(lambda: rig.node._gsplat_stamp == 50 * S and len(rig.node._tf.buffer) == 5, 10.0)
    n = len(rig.diag)
    # /clock frozen at 50 s: /diagnostics still comes once a second (its timer is on wall time)
    assert ros.wait_for(lambda: len(rig.diag) >= n + 2, 8.0), "no /diagnostics while /clock is frozen"
    clock.publish(Clock(clock=ns_to_stamp(5 * S)))  # the simulator restarted
    assert ros.wait_for(lambda: rig.node._tf.resets == 1, 10.0)
    assert len(rig.node._tf.buffer) == 0 and rig.node._gsplat is None
    assert "clock jumped back" in rig.node._tf.last_reset
