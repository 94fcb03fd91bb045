"""attitude core package (ROS-free)."""
