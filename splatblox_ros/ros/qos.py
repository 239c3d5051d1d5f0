"""QoS profiles by role (STYLE rule 7). Every publisher and subscription takes one of these."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Heavy sensor streams (clouds, images, cost images): best effort, newest only; never builds latency.
SENSOR_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)
#: Sensor streams a node must pair with another (the mapper pairs each cost image with the scan
#: nearest in time): best effort, a short history so the partner is still there after a long update.
SENSOR_BUFFER_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)
#: Sensor publishers: reliable publishers match both reliable and best-effort subscribers.
SENSOR_PUB_QOS = QoSProfile(depth=2, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
#: Odometry (LIO-SAM publishes BEST_EFFORT): keep a burst so the tf buffer misses no samples.
ODOMETRY_QOS = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)
#: Maps (ESDF slices, costmaps): reliable, newest only.
MAP_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
#: Commands (/cmd_vel): reliable, newest only.
COMMAND_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
#: Goal and mission publishers: reliable and latched, so a goal sent before the follower starts still
#: arrives. Subscribers use COMMAND_QOS (volatile): a transient-local subscription would not match
#: RViz's volatile goal tool, while a volatile one matches both.
GOAL_QOS = QoSProfile(
    depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
#: /clock
CLOCK_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)
