"""
orient_traj: orientation trajectories from any representation (pure numpy API).

Importing this package never imports rclpy or matplotlib.
"""
from orient_traj.errors import OrientationError
from orient_traj.rotations.kinds import from_quaternion, to_quaternion
from orient_traj.text import format_orientation, parse_orientation, parse_pose
from orient_traj.timing import PROFILES
from orient_traj.trajectory import MAX_SAMPLES, METHODS, plan, Trajectory

__version__ = '0.1.0'

__all__ = [
    'format_orientation', 'from_quaternion', 'MAX_SAMPLES', 'METHODS', 'OrientationError',
    'parse_orientation', 'parse_pose', 'plan', 'PROFILES', 'to_quaternion', 'Trajectory',
]
