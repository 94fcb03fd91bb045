"""report core package (ROS-free)."""
