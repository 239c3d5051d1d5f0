"""Traversability cost volume to a front-region ESDF (ROS-free)."""

from splatblox_ros.core.traversability.cost_esdf import (
    TraversabilityConfig,
    TraversabilityGrids,
    cell_costs,
    cost_volume_esdf,
    euclidean_distance,
    opacity_weight,
    signed_distance_to_lethal,
)
from splatblox_ros.core.traversability.ground import FlatGround, GridGround, GroundModel
from splatblox_ros.core.traversability.region import FrontRegion

__all__ = [
    "FlatGround",
    "FrontRegion",
    "GridGround",
    "GroundModel",
    "TraversabilityConfig",
    "TraversabilityGrids",
    "cell_costs",
    "cost_volume_esdf",
    "euclidean_distance",
    "opacity_weight",
    "signed_distance_to_lethal",
]
