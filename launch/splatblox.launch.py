"""``ros2 launch splatblox_ros splatblox.launch.py robot:=ghost bag:=/path/to/bag rate:=1.0 follower:=false``

The same graph as ``splatblox-launch`` for a real Jazzy install: one process per node, parameters
from the package's ``config/<node>.yaml``, ``robot`` for every node, ``use_sim_time`` when a bag
is replayed (the bag's /clock drives time). Every node is respawned when it dies, as
``splatblox-launch`` does (``respawn``: after ``RESPAWN_DELAY_S``, at most ``RESPAWN_MAX`` times),
so a dead GSplat side leaves fusion on LiDAR alone instead of stopping the graph; the bag replay is not.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

NODES = ["segmentation", "lidar_esdf", "gsplat_mapper", "esdf_fusion"]
RESPAWN_DELAY_S = 0.5  # [s] splatblox-launch's first back-off (--respawn-delay)
RESPAWN_MAX = 5  # restarts per node (splatblox-launch: --respawn-max within a minute)


def _nodes(context):
    share = get_package_share_directory("splatblox_ros")
    robot = LaunchConfiguration("robot").perform(context)
    bag = LaunchConfiguration("bag").perform(context)
    sim_time = bool(bag)
    actions = []
    names = NODES + (["mppi_follower"] if LaunchConfiguration("follower").perform(context).lower() == "true" else [])
    for name in names:
        params = [os.path.join(share, "config", f"{name}.yaml"), {"robot": robot, "use_sim_time": sim_time}]
        actions.append(Node(package="splatblox_ros", executable=name, name=name, output="screen", parameters=params,
                            respawn=True, respawn_delay=RESPAWN_DELAY_S, respawn_max_retries=RESPAWN_MAX))
    if bag:
        rate = LaunchConfiguration("rate").perform(context)
        actions.append(ExecuteProcess(cmd=["splatblox-replay", bag, "--rate", rate, "--clock"], output="screen"))
    return actions


def _dds_profile():
    """The large-data Fast DDS profile (docs/dds.md) for every process, by the rule of ``ros/dds.py``."""
    from splatblox_ros.ros.dds import PROFILE_VARS, dds_env  # noqa: PLC0415 - the package only when the description is generated

    env = dds_env()
    return [SetEnvironmentVariable(v, env[v]) for v in PROFILE_VARS if env.get(v) != os.environ.get(v)]


def generate_launch_description():
    return LaunchDescription(
        _dds_profile()
        + [
            DeclareLaunchArgument("robot", default_value="ghost", description="robot preset: ghost | jackal"),
            DeclareLaunchArgument("bag", default_value="", description="rosbag2 bag to replay (empty: live sensors)"),
            DeclareLaunchArgument("rate", default_value="1.0", description="bag replay rate"),
            DeclareLaunchArgument("follower", default_value="false", description="also start mppi_follower"),
            OpaqueFunction(function=_nodes),
        ]
    )
