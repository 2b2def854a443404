"""Rotation representations and their conversions, vectorised over (..., k) arrays."""
from orient_traj.rotations.axis_angle import (
    axis_angle_from_quaternion, quaternion_from_axis_angle, quaternion_from_rotation_vector,
    rotation_vector_from_quaternion)
from orient_traj.rotations.euler import (
    check_sequence, euler_from_quaternion, quaternion_from_euler)
from orient_traj.rotations.matrix import (
    check_matrix, matrix_from_quaternion, project_to_rotation, quaternion_from_matrix)
from orient_traj.rotations.quaternion import (
    quaternion_conjugate, quaternion_exp, quaternion_log, quaternion_multiply,
    sign_continuous)

__all__ = [
    'axis_angle_from_quaternion', 'check_matrix', 'check_sequence', 'euler_from_quaternion',
    'matrix_from_quaternion', 'project_to_rotation', 'quaternion_conjugate',
    'quaternion_exp', 'quaternion_from_axis_angle', 'quaternion_from_euler',
    'quaternion_from_matrix', 'quaternion_from_rotation_vector', 'quaternion_log',
    'quaternion_multiply', 'rotation_vector_from_quaternion', 'sign_continuous',
]
