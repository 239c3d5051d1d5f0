"""splatblox_ros: traversability-aware Gaussian-splat mapping and MPPI navigation for ROS 2 Jazzy."""

__version__ = "0.1.0"
