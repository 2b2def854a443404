"""Axis–angle pairs (the paper's "rotation pair") and rotation vectors."""
import numpy as np

from orient_traj.rotations.quaternion import quaternion_exp, quaternion_log


def quaternion_from_rotation_vector(v):
    """Convert to unit quaternions (..., 4) from rotation vectors (..., 3) (axis × angle, rad)."""
    return quaternion_exp(np.asarray(v, dtype=float) / 2)


def rotation_vector_from_quaternion(q):
    """Rotation vectors (..., 3) of length ≤ π from unit quaternions (..., 4)."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., 3:4] < 0, -q, q)
    return 2 * quaternion_log(q)


def quaternion_from_axis_angle(values):
    """
    Convert (..., 4) axis x, y, z (any length > 0) and angle (rad) to unit quaternions.

    The caller checks that the axis is non-zero where the angle is non-zero; a zero angle
    gives the identity whatever the axis.
    """
    values = np.asarray(values, dtype=float)
    axis = values[..., :3]
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    unit = np.divide(axis, norm, out=np.zeros_like(axis), where=norm > 0)
    return quaternion_from_rotation_vector(unit * values[..., 3:4])


def axis_angle_from_quaternion(q):
    """
    (..., 4) unit axis and angle in [0, π] from unit quaternions (..., 4).

    The identity gives the axis (1, 0, 0) with angle 0.
    """
    v = rotation_vector_from_quaternion(q)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    axis = np.divide(v, angle, out=np.zeros_like(v), where=angle > 0)
    axis[..., 0] = np.where(angle[..., 0] > 0, axis[..., 0], 1.0)
    return np.concatenate([axis, angle], axis=-1)
