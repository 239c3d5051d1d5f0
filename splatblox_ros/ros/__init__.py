"""rclpy helpers shared by the nodes: QoS by role, parameters from config dataclasses, the odometry
tf buffer, diagnostics, throttled logging and the standard main()."""
