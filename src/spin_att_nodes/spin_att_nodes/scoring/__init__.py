"""scoring core package (ROS-free)."""
