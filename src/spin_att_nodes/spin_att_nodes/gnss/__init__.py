"""gnss core package (ROS-free)."""
