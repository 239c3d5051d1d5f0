"""rosbag2 bag input/output: write MCAP bags, read MCAP and sqlite3 bags, survive truncated files.

The one package that touches bag files. Everything here works on *serialized* (CDR) messages so
that replay and record are byte-exact; :mod:`.messages` turns them into rclpy message objects on request.

One module per concern; only the three marked (rclpy) import rclpy, so reading a bag, scanning a
damaged one and checking chunk compression need no ROS installation:

- :mod:`.model`: :class:`~.model.BagError`, :class:`~.model.BagMessage`, :class:`~.model.TopicInfo`,
  :class:`~.model.BagInfo`, ``absolute_topic``, the Jazzy typestore.
- :mod:`.reader`: ``read_bag``, ``bag_info`` (rosbags' reader, falling back to :mod:`.recovery`).
- :mod:`.recovery`: the MCAP record scanner that reads a damaged file up to its fault.
- :mod:`.chunks`: MCAP chunk compression (zstd, lz4): the argument check and the decoders.
- :mod:`.messages` (rclpy): ``serialize``, ``deserialize``, ``read_messages``, ``message_class``, ``type_name_of``.
- :mod:`.qos` (rclpy): ``qos_from_rclpy`` / ``qos_to_rclpy`` between rclpy and rosbag2's stored profiles.
- :mod:`.writer` (rclpy, for message objects): ``write_bag``, ``BagWriter``.

This file imports nothing, so importing a rclpy-free module of the package stays rclpy-free.
"""
