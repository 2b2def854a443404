"""The ROS 2 shell of orient_traj: the node, its parameters and its messages."""
