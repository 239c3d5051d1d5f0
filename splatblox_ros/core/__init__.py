"""Algorithm cores: numpy/torch only. Nothing under this package may import rclpy or *_msgs."""
