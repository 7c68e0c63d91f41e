"""Rig files, scenarios and the node parameter tables, and their checks (ROS-free: no rclpy)."""
