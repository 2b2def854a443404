"""Test set-up shared by every test: an isolated ROS graph per run."""
import os
import random

# Set before any test imports rclpy: nodes of this run must not hear other runs or machines.
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('MPLBACKEND', 'Agg')
