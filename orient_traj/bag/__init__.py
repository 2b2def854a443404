"""Recording and reading rosbag2-compatible MCAP bags (rclpy is imported only on use)."""
