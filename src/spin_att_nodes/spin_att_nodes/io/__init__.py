"""io core package (ROS-free)."""
