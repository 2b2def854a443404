"""Rotation matrices: to and from quaternions, checks, and projection onto SO(3)."""
import numpy as np

from orient_traj.errors import fail, limit_text, ONE_LINE

ORTHONORMAL_LIMIT = 1e-3


def matrix_from_quaternion(q):
    """Rotation matrices (..., 3, 3) from unit (..., 4) x, y, z, w quaternions."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack([
        1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
        2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
        2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
    ], axis=-1)
    return m.reshape(q.shape[:-1] + (3, 3))


def quaternion_from_matrix(m):
    """Convert rotation matrices (..., 3, 3) to unit quaternions (..., 4) (Shepperd)."""
    m = np.asarray(m, dtype=float)
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    decision = np.stack([m[..., 0, 0], m[..., 1, 1], m[..., 2, 2], trace], axis=-1)
    choice = np.argmax(decision, axis=-1)[..., None]
    candidates = np.stack([
        np.stack([1 - trace + 2 * m[..., 0, 0], m[..., 1, 0] + m[..., 0, 1],
                  m[..., 2, 0] + m[..., 0, 2], m[..., 2, 1] - m[..., 1, 2]], axis=-1),
        np.stack([m[..., 1, 0] + m[..., 0, 1], 1 - trace + 2 * m[..., 1, 1],
                  m[..., 2, 1] + m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0]], axis=-1),
        np.stack([m[..., 2, 0] + m[..., 0, 2], m[..., 2, 1] + m[..., 1, 2],
                  1 - trace + 2 * m[..., 2, 2], m[..., 1, 0] - m[..., 0, 1]], axis=-1),
        np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                  m[..., 1, 0] - m[..., 0, 1], 1 + trace], axis=-1),
    ], axis=-2)
    q = np.take_along_axis(candidates, choice[..., None], axis=-2)[..., 0, :]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def project_to_rotation(m):
    """
    Nearest rotation (Frobenius) to each (..., 3, 3) matrix, by SVD.

    Returns
    -------
    rotation : ndarray, shape (..., 3, 3)
    moved : ndarray, shape (...)
        ‖rotation − m‖ (Frobenius): how far the projection moved each matrix.

    """
    m = np.asarray(m, dtype=float)
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    d = np.where(d == 0, 1.0, d)
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    r = u @ vt
    return r, np.linalg.norm(r - m, axis=(-2, -1))


def orthonormality_defect(m):
    """‖MᵀM − I‖ (Frobenius) of each (..., 3, 3) matrix."""
    m = np.asarray(m, dtype=float)
    # Entries near the float range overflow: the defect is then infinite, and refused.
    with np.errstate(over='ignore', invalid='ignore'):
        defect = np.linalg.norm(np.swapaxes(m, -1, -2) @ m - np.eye(3), axis=(-2, -1))
    return np.where(np.isnan(defect), np.inf, defect)


def check_matrix(m, name='matrix', orthonormalize=False):
    """
    Validate one 3×3 rotation matrix and return it projected onto SO(3).

    Parameters
    ----------
    m : array_like, shape (3, 3)
        The matrix.
    name : str
        The input's name for the error message.
    orthonormalize : bool
        Project any matrix with det > 0, however far from a rotation.

    Returns
    -------
    rotation : ndarray, shape (3, 3)
    moved : float
        How far (Frobenius) the projection moved ``m``.

    Raises
    ------
    OrientationError
        When ``m`` is not finite, has det ≤ 0, or (without ``orthonormalize``) has
        ‖MᵀM − I‖ > 1e-3.

    """
    m = np.asarray(m, dtype=float)
    if not np.all(np.isfinite(m)):
        fail(name, 'matrix values must be finite',
             np.array2string(m.ravel(), separator=', ', max_line_width=ONE_LINE))
    det = float(np.linalg.det(m))
    if det <= 0:
        fail(name, 'matrix is not a rotation: det(R) must be > 0', f'det(R) = {det:.3g}')
    defect = float(orthonormality_defect(m))
    if defect > ORTHONORMAL_LIMIT and not orthonormalize:
        fail(name, 'matrix is not a rotation',
             f'|RᵀR − I| = {defect:.2f} (limit {limit_text(ORTHONORMAL_LIMIT)})')
    r, moved = project_to_rotation(m)
    return r, float(moved)
