"""earth core package (ROS-free)."""
