"""The mppi_follower node over real DDS: costmap, odometry and goal in, /cmd_vel out at the control rate."""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path

from splatblox_ros.convert.geometry import odometry_from_transform, pose_stamped
from splatblox_ros.convert.occupancy import costmap_to_occupancy
from splatblox_ros.convert.time import make_header
from splatblox_ros.core.grid import Grid2D
from splatblox_ros.core.transforms import pose2d
from splatblox_ros.nodes.mppi_follower import GOAL_SUB_QOS, MppiFollowerNode
from splatblox_ros.ros.params import ParameterError
from splatblox_ros.ros.qos import MAP_QOS, ODOMETRY_QOS

pytestmark = pytest.mark.ros

PARAMS = {"robot": "jackal", "batch_size": 300, "controller_frequency": 20.0}


def _diag_values(box) -> dict:
    for _, msg in reversed(box):
        for st in msg.status:
            if st.name == "splatblox/mppi_follower":
                return {kv.key: kv.value for kv in st.values} | {"_message": st.message}
    return {}


def test_costmap_odometry_goal_in_cmd_vel_out_at_the_control_rate(ros):
    node = ros.make(MppiFollowerNode, PARAMS)
    cmds = ros.subscribe(Twist, "/cmd_vel", MAP_QOS)
    plans = ros.subscribe(Path, "/mppi/plan", MAP_QOS)
    diags = ros.subscribe(DiagnosticArray, "/diagnostics", MAP_QOS)
    pub_odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
    pub_map = ros.publisher(OccupancyGrid, "/fused_costmap", MAP_QOS)
    pub_goal = ros.publisher(PoseStamped, "/goal_pose", GOAL_SUB_QOS)
    assert ros.wait_for_subscribers(pub_odom) and ros.wait_for_subscribers(pub_map) and ros.wait_for_subscribers(pub_goal)
    clock = ros.probe.get_clock()
    grid = Grid2D.centred((0.0, 0.0), 10.0, 10.0, 0.05, fill=0, dtype=np.uint8)
    grid.data[:, 150:160] = 254  # a wall at x = 2.5..3.0 with a gap at the top
    grid.data[180:, 150:160] = 0

    fed = [0]

    def feed():  # odometry at 20 Hz, the costmap at 5 Hz (the fused costmap's rate in the graph: 2-10 Hz)
        now = clock.now().nanoseconds
        pub_odom.publish(odometry_from_transform(pose2d(0.0, 0.0, 0.0), make_header("odom", now), "base_link"))
        if fed[0] % 4 == 0:
            pub_map.publish(costmap_to_occupancy(grid, make_header("odom", now)))
        fed[0] += 1

    for _ in range(5):
        feed()
        ros.wait_for(lambda: False, timeout=0.05)
    assert ros.wait_for(lambda: len(cmds) >= 3, timeout=10.0), "no /cmd_vel while idle"
    assert not any(m.linear.x for _, m in cmds)  # idle: zero commands
    # a goal inside the wall is rejected; the follower stays idle
    pub_goal.publish(pose_stamped(pose2d(2.7, 0.0, 0.0), make_header("odom", clock.now().nanoseconds)))
    ros.wait_for(lambda: False, timeout=0.3)
    assert node._ctrl.state == "idle"
    pub_goal.publish(pose_stamped(pose2d(4.0, 0.0, 0.0), make_header("odom", clock.now().nanoseconds)))
    n0 = len(cmds)
    for _ in range(30):  # 1.5 s of fresh inputs: the first guide plan (its graphs are built once per map shape)
        feed()
        ros.wait_for(lambda: False, timeout=0.05)
    # a standing robot (odometry twist 0) gets commands within one acceleration step: non-zero
    assert max(abs(m.linear.x) + abs(m.angular.z) for _, m in cmds[n0:]) > 0.02
    assert ros.wait_for(lambda: plans, timeout=5.0)
    n1 = len(cmds)
    for _ in range(30):  # then 1.5 s more: the steady control rate
        feed()
        ros.wait_for(lambda: False, timeout=0.05)
    times = [t for t, _ in cmds[n1:]]
    rate = (len(times) - 1) / (times[-1] - times[0])
    assert 12.0 < rate < 25.0, f"cmd_vel at {rate:.1f} Hz, expected ~20"
    plan = np.array([[p.pose.position.x, p.pose.position.y] for p in plans[-1][1].poses])
    assert plan[:, 1].max() > 4.0  # the guide path goes round the wall through the gap
    assert ros.wait_for(lambda: _diag_values(diags).get("state") == "following", timeout=5.0)
    # stop feeding: costmap and odometry go stale -> zero command with the reason
    ok = ros.wait_for(lambda: "stale" in _diag_values(diags).get("reason", ""), timeout=5.0)
    assert ok, [(k, v) for k, v in _diag_values(diags).items() if not k.startswith(("rate", "time"))]
    # /cmd_vel and /diagnostics are separate topics: the zero command published in the same cycle
    # as the "stale" status may be taken by the test's executor after it, so wait for it
    assert ros.wait_for(lambda: cmds[-1][1].linear.x == 0.0 and cmds[-1][1].angular.z == 0.0, timeout=2.0), cmds[-1][1]


def test_bad_parameter_fails_at_start_naming_it(ros):
    with pytest.raises(ParameterError, match="batch_size"):
        ros.make(MppiFollowerNode, {"batch_size": 0})
    with pytest.raises(ParameterError, match="robot"):
        ros.make(MppiFollowerNode, {"robot": "no_such_robot"})


def test_waypoints_path_and_twist_stamped(ros):
    node = ros.make(MppiFollowerNode, PARAMS | {"use_twist_stamped": True})
    cmds = ros.subscribe(TwistStamped, "/cmd_vel", MAP_QOS)
    pub_odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
    pub_map = ros.publisher(OccupancyGrid, "/fused_costmap", MAP_QOS)
    pub_wp = ros.publisher(Path, "/waypoints", GOAL_SUB_QOS)
    assert ros.wait_for_subscribers(pub_odom) and ros.wait_for_subscribers(pub_map) and ros.wait_for_subscribers(pub_wp)
    clock = ros.probe.get_clock()
    grid = Grid2D.centred((0.0, 0.0), 10.0, 10.0, 0.05, fill=0, dtype=np.uint8)
    now = clock.now().nanoseconds
    pub_odom.publish(odometry_from_transform(pose2d(0.0, 0.0, 0.0), make_header("odom", now), "base_link"))
    pub_map.publish(costmap_to_occupancy(grid, make_header("odom", now)))
    path = Path(header=make_header("odom", now))
    path.poses = [pose_stamped(pose2d(x, y, 0.0), make_header("odom", now)) for x, y in ((1.0, 1.0), (2.0, -1.0), (3.0, 0.0))]
    assert ros.wait_for(lambda: node._ctrl._costmap_grid is not None, timeout=5.0)
    pub_wp.publish(path)
    assert ros.wait_for(lambda: node._ctrl.mission is not None, timeout=5.0)
    goals = node._ctrl.mission.goals
    assert [(g.x, g.y) for g in goals] == [(1.0, 1.0), (2.0, -1.0), (3.0, 0.0)]
    assert np.isnan(goals[0].yaw) and goals[-1].yaw == 0.0  # positions only, except the last
    assert ros.wait_for(lambda: len(cmds) >= 3, timeout=5.0)
    assert cmds[-1][1].header.frame_id == "base_link"


def test_global_costmap_is_published_only_while_subscribed(ros):
    node = ros.make(MppiFollowerNode, PARAMS | {"global_costmap.publish_rate_hz": 5.0, "global_costmap.size": 40.0})
    sent = []
    publish = node._pub_global.publish
    node._pub_global.publish = lambda msg: (sent.append(msg), publish(msg))  # counts what the node sends
    diags = ros.subscribe(DiagnosticArray, "/diagnostics", MAP_QOS)
    pub_odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
    pub_map = ros.publisher(OccupancyGrid, "/fused_costmap", MAP_QOS)
    assert ros.wait_for_subscribers(pub_odom) and ros.wait_for_subscribers(pub_map)
    clock = ros.probe.get_clock()
    grid = Grid2D.centred((0.0, 0.0), 10.0, 10.0, 0.05, fill=0, dtype=np.uint8)
    grid.data[:, 150:160] = 254  # a wall at x = 2.5..3.0
    grid.data[:20] = 255  # an unobserved strip at the bottom
    now = clock.now().nanoseconds
    pub_odom.publish(odometry_from_transform(pose2d(0.0, 0.0, 0.0), make_header("odom", now), "base_link"))
    pub_map.publish(costmap_to_occupancy(grid, make_header("odom", now)))
    assert ros.wait_for(lambda: node._ctrl.global_costmap is not None, timeout=5.0)
    ros.wait_for(lambda: False, timeout=0.6)  # three publishing periods without a subscriber
    assert not sent
    maps = ros.subscribe(OccupancyGrid, "/mppi/global_costmap", MAP_QOS)
    assert ros.wait_for(lambda: maps, timeout=5.0), "no /mppi/global_costmap while subscribed"
    msg = maps[-1][1]
    assert msg.header.frame_id == "odom" and msg.info.resolution == pytest.approx(0.1)
    assert (msg.info.width, msg.info.height) == (400, 400)
    values = np.frombuffer(bytes(msg.data), np.int8).reshape(400, 400)
    ox, oy = msg.info.origin.position.x, msg.info.origin.position.y

    def at(x, y):
        return int(values[int((y - oy) / 0.1), int((x - ox) / 0.1)])

    assert at(2.75, 0.0) == 100 and at(0.0, 0.0) == 0  # the wall lethal (Nav2 value 100), free cleared
    assert at(0.0, -4.8) == -1 and at(15.0, 15.0) == -1  # unobserved and never seen: unknown
    assert ros.wait_for(lambda: _diag_values(diags).get("route_switches") == "0", timeout=5.0)
