"""Run data, metrics, plots and rosbag2 bags of rig runs (ROS-free: no rclpy)."""
