"""The follower's ROS-only knobs (control rate, Twist/TwistStamped, rollout markers) belong to the
node, not to the core config: same parameter names, defaults and start-up errors as before."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from visualization_msgs.msg import MarkerArray

from splatblox_ros.convert.geometry import odometry_from_transform, pose_stamped
from splatblox_ros.convert.navigation import rollout_markers
from splatblox_ros.convert.occupancy import costmap_to_occupancy
from splatblox_ros.convert.time import make_header
from splatblox_ros.core.mppi import Goal, MppiConfig, MppiController, RobotState, replace_nested
from splatblox_ros.core.robot import load_robot
from splatblox_ros.core.transforms import pose2d
from splatblox_ros.nodes.mppi_follower import GOAL_SUB_QOS, FollowerNodeConfig, MppiFollowerNode
from splatblox_ros.ros.params import ParameterError
from splatblox_ros.ros.qos import MAP_QOS, ODOMETRY_QOS
from test.core.mppi import scenes

NODE_KNOBS = {"controller_frequency": 20.0, "use_twist_stamped": False, "visualize_rollouts": 50}


def _old_rollout_subset(res, k: int):
    """The subset the controller used to put in ``ControlInfo.rollouts`` (kept here as the reference)."""
    k = min(k, res.x.shape[1])
    if not k:
        return None
    idx = np.linspace(0, res.x.shape[1] - 1, k).astype(int)
    return np.stack([res.x[:, idx].T, res.y[:, idx].T], axis=2)


def test_the_core_config_has_no_ros_knobs():
    names = {f.name for f in dataclasses.fields(MppiConfig)}
    assert not names & set(NODE_KNOBS)
    assert {f.name: f.default for f in dataclasses.fields(FollowerNodeConfig)} == NODE_KNOBS


@pytest.mark.parametrize("k", [0, 1, 7, 50, 300, 5000])
def test_rollout_sample_equals_the_old_subset(k):
    robot = load_robot("jackal")
    ctrl = MppiController(replace_nested(MppiConfig(robot="jackal"), batch_size=300), robot)
    ctrl.set_costmap(scenes.corridor(1.2, robot.inscribed_radius), 0)
    ctrl.set_goal(Goal(5.0, 0.3))
    for step in range(4):
        now = step * 50_000_000
        ctrl.refresh_costmap(now)
        _, info = ctrl.compute(RobotState(-5.0 + 0.02 * step, 0.0, 0.1, 0.3, 0.0, 0.05, now), now)
        assert info.result is ctrl.last_result
        got, ref = info.result.rollout_sample(k), _old_rollout_subset(info.result, k)
        assert (got is None and ref is None) or (got.dtype == ref.dtype and np.array_equal(got, ref))


def test_no_result_when_mppi_did_not_run():
    ctrl = MppiController(replace_nested(MppiConfig(robot="jackal"), batch_size=50), load_robot("jackal"))
    _, info = ctrl.compute(RobotState(0.0, 0.0, 0.0), 0)
    assert info.state == "idle" and info.result is None


@pytest.mark.ros
def test_node_declares_its_knobs_with_the_old_defaults(ros):
    node = ros.make(MppiFollowerNode, {"robot": "jackal", "batch_size": 64})
    for name, default in NODE_KNOBS.items():
        assert node.get_parameter(name).value == default, name
    assert node._node_cfg == FollowerNodeConfig()


@pytest.mark.ros
@pytest.mark.parametrize("name, value, message", [
    ("controller_frequency", 0.0, r"parameter 'controller_frequency' must be in \(0.0, 1000.0\], got 0.0"),
    ("controller_frequency", 2000.0, r"parameter 'controller_frequency' must be in \(0.0, 1000.0\], got 2000.0"),
    ("visualize_rollouts", -1, r"parameter 'visualize_rollouts' must be in \[0, 100000\], got -1"),
    ("use_twist_stamped", "yes", r"parameter 'use_twist_stamped'"),
])
def test_a_bad_knob_fails_at_start_naming_it(ros, name, value, message):
    with pytest.raises(ParameterError, match=message):
        ros.make(MppiFollowerNode, {"robot": "jackal", "batch_size": 64, name: value})


@pytest.mark.ros
def test_rollout_markers_show_visualize_rollouts_candidates(ros):
    node = ros.make(MppiFollowerNode, {"robot": "jackal", "batch_size": 64, "visualize_rollouts": 5})
    markers = ros.subscribe(MarkerArray, "/mppi/rollouts", MAP_QOS)
    pub_odom = ros.publisher(Odometry, "/lio_sam/mapping/odometry", ODOMETRY_QOS)
    pub_map = ros.publisher(OccupancyGrid, "/fused_costmap", MAP_QOS)
    pub_goal = ros.publisher(PoseStamped, "/goal_pose", GOAL_SUB_QOS)
    assert ros.wait_for_subscribers(pub_odom) and ros.wait_for_subscribers(pub_map) and ros.wait_for_subscribers(pub_goal)
    clock = ros.probe.get_clock()
    grid = scenes.empty((10.0, 10.0))
    published = []
    publish = node._pub_rollouts.publish
    node._pub_rollouts.publish = lambda msg: (published.append(node._ctrl.last_result), publish(msg))

    def feed():
        now = clock.now().nanoseconds
        pub_odom.publish(odometry_from_transform(pose2d(0.0, 0.0, 0.0), make_header("odom", now), "base_link"))
        pub_map.publish(costmap_to_occupancy(grid, make_header("odom", now)))

    feed()
    assert ros.wait_for(lambda: node._ctrl._costmap_grid is not None, timeout=5.0)
    pub_goal.publish(pose_stamped(pose2d(3.0, 0.0, 0.0), make_header("odom", clock.now().nanoseconds)))
    for _ in range(10):
        feed()
        if ros.wait_for(lambda: markers, timeout=0.1):
            break
    assert ros.wait_for(lambda: markers, timeout=5.0), "no /mppi/rollouts while subscribed"
    msg = markers[-1][1]
    res = published[-1]
    assert res is not None and res.rollout_sample(5).shape[0] == 5
    expected = rollout_markers(res.rollout_sample(5), make_header("odom", 0))  # one LINE_LIST over 5 rollouts
    assert len(msg.markers) == len(expected.markers) == 1
    assert len(msg.markers[0].points) == len(expected.markers[0].points) > 0
