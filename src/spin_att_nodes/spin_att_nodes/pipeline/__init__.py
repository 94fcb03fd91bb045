"""Streaming stages shared by the ROS nodes and `spin-att process`."""
