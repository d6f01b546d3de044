"""The ROS 2 node graph of led_ros: sim, demonstrator and policy (msg_docs/topics.md).

One node class per module, each module ending in ``main(args=None)``, the console script that
``ros2 run led_ros <name>`` starts.  ``led_ros.messages`` holds the conversions between the
core's arrays and the ROS messages, usable without any node.
"""
