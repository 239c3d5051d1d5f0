"""Outdoor vegetation simulator (ROS-free core).

Public API (stable; other parts build on it):

- ``make_scenario(name, seed, robot) -> Scenario``: S1-S4, L1, L2, T1 (``SCENARIOS``); a scenario holds
  the ``world``, ``start`` / ``goal`` poses (x, y, yaw) and ``waypoints`` [K, 2].
- ``World``: ``lidar_scan(T_odom_lidar, stamp_ns)`` -> organized [32, 1024] ``OS1_DTYPE`` scan,
  ``lidar_scan_labeled`` (+ per-ray class and object), ``render(camera, T_odom_cam, stamp_ns)`` ->
  ``Frame(rgb, class_id, depth)``, ``traversability_grid(resolution, bounds)`` -> ``Grid2D`` of
  ``FREE/PLIABLE/RIGID``, ``cost_grid``, ``place_robot``, ``step(cmd, dt)`` -> ``StepResult``,
  true poses ``T_odom_base`` / ``T_odom_lidar`` / ``T_odom_camera``.
- ``CLASS_TABLE`` (``sim.classes``): id, name, kind (rigid / pliable / ground / sky), cost in [0, 1].
- ``OdometryModel`` / ``OdometryConfig``: LIO-SAM-style odometry with optional drift and noise.
- ``Simulator`` (``sim.runner``): time, sensor schedule and odometry around a world, for the node
  and the bag writer.
"""

from splatblox_ros.sim.classes import (
    CLASS_TABLE,
    CLASSES,
    GROUND,
    PLIABLE_KIND,
    RIGID_KIND,
    SKY_ID,
    UNKNOWN_ID,
    ClassTable,
    SemanticClass,
)
from splatblox_ros.sim.ground import GroundMap, Heightfield
from splatblox_ros.sim.lidar import OS1_DTYPE, LidarConfig
from splatblox_ros.sim.objects import Objects, ObjectsBuilder
from splatblox_ros.sim.odometry import OdometryConfig, OdometryModel
from splatblox_ros.sim.render import Frame, RenderConfig
from splatblox_ros.sim.robots import RobotState
from splatblox_ros.sim.scenarios import BLOCKED_FOR_GEOMETRY, SCENARIOS, Scenario, make_scenario
from splatblox_ros.sim.world import FREE, PLIABLE, RIGID, LidarScan, StepResult, World

__all__ = [
    "CLASS_TABLE", "CLASSES", "GROUND", "PLIABLE_KIND", "RIGID_KIND", "SKY_ID", "UNKNOWN_ID", "ClassTable", "SemanticClass",
    "GroundMap", "Heightfield", "OS1_DTYPE", "LidarConfig", "Objects", "ObjectsBuilder", "OdometryConfig", "OdometryModel",
    "Frame", "RenderConfig", "RobotState", "BLOCKED_FOR_GEOMETRY", "SCENARIOS", "Scenario", "make_scenario", "FREE", "PLIABLE", "RIGID", "LidarScan", "StepResult", "World",
]
