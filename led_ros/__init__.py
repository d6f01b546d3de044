"""led_ros: learning by experience and demonstration (Pagliuca & Nolfi 2015) on ROS 2."""

__version__ = "0.1.0"
