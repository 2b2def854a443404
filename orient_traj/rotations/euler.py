"""Euler angles in all 12 sequences, intrinsic (UPPER) and extrinsic (lower), as scipy."""
import numpy as np

from orient_traj.errors import fail, warn as warn_user
from orient_traj.rotations.quaternion import quaternion_multiply

GIMBAL_LIMIT = 1e-6
_AXIS = {'x': 0, 'y': 1, 'z': 2}


def check_sequence(seq, name='euler'):
    """
    Return ``seq`` if it is one of the 24 conventions, else raise OrientationError.

    Parameters
    ----------
    seq : str
        Three letters of x/y/z (extrinsic) or X/Y/Z (intrinsic), no two adjacent alike.
    name : str
        The input's name for the error message.

    """
    if not isinstance(seq, str) or len(seq) != 3 or not (
            set(seq) <= set('xyz') or set(seq) <= set('XYZ')) or \
            seq[0] == seq[1] or seq[1] == seq[2]:
        fail(name, 'Euler sequence must be 3 letters of xyz (extrinsic) or XYZ (intrinsic), '
             'no two adjacent alike', repr(seq))
    return seq


def _elementary(axis, angle):
    q = np.zeros(angle.shape + (4,))
    q[..., 3] = np.cos(angle / 2)
    q[..., axis] = np.sin(angle / 2)
    return q


def quaternion_from_euler(seq, angles):
    """
    Convert Euler angles (..., 3) in radians to unit quaternions (..., 4).

    Parameters
    ----------
    seq : str
        ``'ZXZ'`` (intrinsic, rotating axes) or ``'zxz'`` (extrinsic, fixed axes), etc.
    angles : array_like, shape (..., 3)
        The three angles in the order of ``seq``.

    """
    check_sequence(seq)
    angles = np.asarray(angles, dtype=float)
    axes = [_AXIS[c] for c in seq.lower()]
    q = _elementary(axes[0], angles[..., 0])
    for i in (1, 2):
        e = _elementary(axes[i], angles[..., i])
        q = quaternion_multiply(q, e) if seq.isupper() else quaternion_multiply(e, q)
    return q


def euler_from_quaternion(seq, q, warn=True):
    """
    Euler angles (..., 3) of unit quaternions (..., 4), in scipy's ranges.

    Within 1e-6 rad of gimbal lock the third angle is set to 0 (deterministic, as scipy)
    and a ``UserWarning`` is issued unless ``warn`` is False.

    Parameters
    ----------
    seq : str
        One of the 24 conventions (see :func:`check_sequence`).
    q : array_like, shape (..., 4)
        Unit quaternions, x, y, z, w.
    warn : bool
        Issue the gimbal-lock warning.

    """
    # Bernardes & Viollet (2022), the algorithm scipy uses, so results compare one to one.
    check_sequence(seq)
    q = np.asarray(q, dtype=float)
    extrinsic = seq.islower()
    axes = [_AXIS[c] for c in seq.lower()]
    if not extrinsic:
        axes = axes[::-1]
    i, j, k = axes
    symmetric = i == k
    if symmetric:
        k = 3 - i - j
    sign = (i - j) * (j - k) * (k - i) // 2
    if symmetric:
        a, b, c, d = q[..., 3], q[..., i], q[..., j], q[..., k] * sign
    else:
        a = q[..., 3] - q[..., j]
        b = q[..., i] + q[..., k] * sign
        c = q[..., j] + q[..., 3]
        d = q[..., k] * sign - q[..., i]
    half_sum = np.arctan2(b, a)
    half_diff = np.arctan2(d, c)
    angles = np.zeros(a.shape + (3,))
    angles[..., 1] = 2 * np.arctan2(np.hypot(c, d), np.hypot(a, b))
    first, third = (0, 2) if extrinsic else (2, 0)
    near0 = np.abs(angles[..., 1]) <= GIMBAL_LIMIT
    near_pi = np.abs(angles[..., 1] - np.pi) <= GIMBAL_LIMIT
    regular = ~(near0 | near_pi)
    if warn and not np.all(regular):
        warn_user('Gimbal lock detected: the third Euler angle is set to zero since the angles '
                  'are not unique there.', stacklevel=2)
    angles[..., 0] = np.where(near0, 2 * half_sum, 2 * half_diff * (-1 if extrinsic else 1))
    angles[..., first] = np.where(regular, half_sum - half_diff, angles[..., first])
    third_angle = np.where(regular, half_sum + half_diff, angles[..., third])
    if not symmetric:
        third_angle = third_angle * sign
        angles[..., 1] -= np.pi / 2
    angles[..., third] = third_angle
    # Only the outer angles wrap (into [−π, π], keeping +π as scipy does); the middle one
    # is already in [0, π] or [−π/2, π/2].
    outer = angles[..., [0, 2]]
    angles[..., [0, 2]] = np.where(outer > np.pi, outer - 2 * np.pi,
                                   np.where(outer < -np.pi, outer + 2 * np.pi, outer))
    return angles
