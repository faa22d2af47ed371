"""ROS-free algorithm core: numpy, numba, scipy and trimesh only (no rclpy, no messages)."""
