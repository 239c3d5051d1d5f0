"""mppi_follower under the faults of issue #20: a costmap from before a clock jump is stale, the
"costmap stale" safety stop is logged throttled (it was 299 lines in 10 min), odometry loss and
bad odometry show in /diagnostics."""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry

from splatblox_ros.convert.geometry import odometry_from_transform, pose_stamped
from splatblox_ros.convert.occupancy import costmap_to_occupancy
from splatblox_ros.convert.time import make_header
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.mppi import Goal, MppiConfig, MppiController, RobotState
from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.transforms import pose2d
from splatblox_ros.nodes.mppi_follower import GOAL_SUB_QOS, MppiFollowerNode
from splatblox_ros.ros.qos import MAP_QOS, ODOMETRY_QOS

S = 1_000_000_000


def _free(res=0.05):
    return Grid2D.centred((0.0, 0.0), 10.0, 10.0, res, fill=0, dtype=np.uint8)


def test_a_costmap_stamped_in_the_future_is_stale():
    ctrl = MppiController(MppiConfig(batch_size=64, robot="jackal"), load_robot("jackal"))
    ctrl.set_costmap(_free(), 100 * S)  # from the previous loop of a bag
    ctrl.set_goal(Goal(3.0, 0.0), 10 * S)
    cmd, info = ctrl.compute(RobotState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10 * S), 10 * S)  # now: 90 s earlier
    assert np.all(cmd == 0) and "costmap stale" in info.reason and "future" in info.reason
    ctrl.set_costmap(_free(), 10 * S)  # the new timeline's costmap: fresh again
    cmd, info = ctrl.compute(RobotState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10 * S + S // 20), 10 * S + S // 20)
    assert "stale" not in info.reason, info.reason


class _Logger:
    def __init__(self, inner):
        self.inner, self.lines = inner, []

    def warning(self, msg, *a, **k):
        self.lines.append(msg)

    def info(self, msg, *a, **k):
        pass

    def error(self, msg, *a, **k):
        self.lines.append(msg)


@pytest.mark.ros
def test_costmap_stale_is_logged_throttled_and_odometry_loss_is_said(ros, monkeypatch):
    node = ros.make(MppiFollowerNode, {"robot": "ghost", "batch_size": 64, "controller_frequency": 20.0,
                                       "odometry_timeout_s": 0.5})
    log = _Logger(node.get_logger())
    node._log._logger = log  # the node's throttled logger
    monkeypatch.setattr(node, "get_logger", lambda: log)
    diags = ros.subscribe(DiagnosticArray, "/diagnostics", MAP_QOS)
    pub_odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
    pub_map = ros.publisher(OccupancyGrid, "/fused_costmap", MAP_QOS)
    pub_goal = ros.publisher(PoseStamped, "/goal_pose", GOAL_SUB_QOS)
    assert ros.wait_for_subscribers(pub_odom) and ros.wait_for_subscribers(pub_map) and ros.wait_for_subscribers(pub_goal)
    clock = ros.probe.get_clock()
    now = clock.now().nanoseconds
    pub_map.publish(costmap_to_occupancy(_free(), make_header("odom", now)))
    ros.wait_for(lambda: node._ctrl.costmap_stamp_ns is not None, 5.0)
    pub_goal.publish(pose_stamped(pose2d(3.0, 0.0, 0.0), make_header("odom", now)))
    assert ros.wait_for(lambda: node._ctrl.state == "following", 5.0)
    # odometry keeps coming, the costmap does not: 3 s of "costmap stale" at 20 Hz = 60 cycles
    end = clock.now().nanoseconds + 3 * S
    while clock.now().nanoseconds < end:
        pub_odom.publish(odometry_from_transform(pose2d(0, 0, 0), make_header("odom", clock.now().nanoseconds), "base_link"))
        ros.wait_for(lambda: False, timeout=0.05)
    stale = [m for m in log.lines if "costmap stale" in m]
    assert 1 <= len(stale) <= 2, stale  # once per 5 s per cause, not once per cycle
    # odometry stops: /diagnostics says so within its timeout (+ one publish period)
    def message():
        for _, msg in reversed(diags):
            for st in msg.status:
                if st.name == "splatblox/mppi_follower":
                    return st.message
        return ""
    assert ros.wait_for(lambda: "odometry lost" in message(), 3.0), message()
    # odometry returns: the message clears on its own
    def recovered():
        pub_odom.publish(odometry_from_transform(pose2d(0, 0, 0), make_header("odom", clock.now().nanoseconds), "base_link"))
        return "odometry lost" not in message()
    assert ros.wait_for(recovered, 3.0, period=0.05), message()
