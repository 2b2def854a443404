"""The ROS 2 shell of orient_traj: the only place, with bag/, that imports rclpy."""
