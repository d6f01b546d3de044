"""MCAP recordings of rollouts, in the rosbag2 layout (see msg_docs/recording.md).

* ``schemas``: the ros2msg definition text and RIHS01 hash of a message type, as rosbag2 stores them;
* ``writer``: ``BagWriter``, a rosbag2-layout MCAP writer (bag directory, metadata.yaml, chunks,
  indexes, statistics), safe against a kill at any moment;
* ``reader``: ``open_bag``, which reads led_ros's recordings and ``ros2 bag record`` ones and
  recovers every completed chunk of a file cut short;
* ``rollouts``: engine rollouts written as recordings of the node graph, and recorded
  (sensors, command) pairs read back as demonstrations;
* ``plot``: a recording's trajectories, arena and objects as a PNG (``led-ros plot-bag``).

The ``record`` and ``replay`` nodes are ``led_ros.nodes.record`` and ``led_ros.nodes.replay``.
Reading needs no ROS; writing serialises with rclpy.
"""
