"""sim core package (ROS-free)."""
