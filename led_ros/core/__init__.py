"""ROS-free learning core: networks, xNES and the learning conditions."""
