"""ROS-free readers for public datasets (KITTI, SemanticKITTI, RELLIS-3D)."""
