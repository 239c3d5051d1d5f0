"""Nav2-style MPPI follower core (ROS-free): optimizer, motion models, critics, guide path,
goals/waypoints, freeze detection and recovery. Entry point: :class:`MppiController`."""

from splatblox_ros.core.mppi.config import ALL_CRITICS, MppiConfig, replace_nested
from splatblox_ros.core.mppi.controller import ControlInfo, Event, FollowerState, MppiController, RobotState
from splatblox_ros.core.mppi.goals import Goal, GoalRejected

__all__ = [
    "ALL_CRITICS",
    "ControlInfo",
    "Event",
    "FollowerState",
    "Goal",
    "GoalRejected",
    "MppiConfig",
    "MppiController",
    "RobotState",
    "replace_nested",
]
