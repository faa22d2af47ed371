"""ROS 2 glue: the only modules that import rclpy or message packages."""
