"""Quaternion algebra in x, y, z, w order: product, conjugate, exp, log, sign continuity."""
import numpy as np


def quaternion_multiply(p, q):
    """Hamilton product ``p ⊗ q`` of (..., 4) x, y, z, w arrays (broadcasting)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    px, py, pz, pw = np.moveaxis(p, -1, 0)
    qx, qy, qz, qw = np.moveaxis(q, -1, 0)
    return np.stack([
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
        pw * qw - px * qx - py * qy - pz * qz,
    ], axis=-1)


def quaternion_conjugate(q):
    """Conjugate (the inverse of a unit quaternion) of (..., 4) x, y, z, w arrays."""
    q = np.array(q, dtype=float)
    q[..., :3] *= -1.0
    return q


def quaternion_exp(v):
    """
    Exponential of pure quaternions given as (..., 3) vectors; unit (..., 4) result.

    Parameters
    ----------
    v : array_like, shape (..., 3)
        The vector part; its length is half the rotation angle.

    """
    v = np.asarray(v, dtype=float)
    theta = np.linalg.norm(v, axis=-1)
    # sin(θ)/θ, exact at θ = 0 (np.sinc is sin(πx)/(πx)).
    scale = np.sinc(theta / np.pi)
    return np.concatenate([v * scale[..., None], np.cos(theta)[..., None]], axis=-1)


def quaternion_log(q):
    """Logarithm of unit (..., 4) quaternions as (..., 3) vectors (half-angle × axis)."""
    q = np.asarray(q, dtype=float)
    vec = q[..., :3]
    norm = np.linalg.norm(vec, axis=-1)
    angle = np.arctan2(norm, q[..., 3])
    with np.errstate(invalid='ignore', divide='ignore'):
        scale = np.where(norm > 1e-12, angle / norm, 1.0 / np.where(q[..., 3] == 0, 1, q[..., 3]))
    return vec * scale[..., None]


def sign_continuous(q, *others):
    """
    Flip signs along axis 0 so that consecutive quaternions never jump to the far side.

    Parameters
    ----------
    q : ndarray, shape (N, 4)
        Unit quaternions of a trajectory.
    *others : ndarray, shape (N, ...)
        Arrays (derivatives of ``q``) that must be flipped with it.

    Returns
    -------
    ndarray or tuple of ndarray
        ``q`` (and ``others``) with q[i]·q[i-1] >= 0 for every i.

    """
    dots = np.einsum('ij,ij->i', q[1:], q[:-1])
    flips = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    out = tuple(a * flips.reshape((-1,) + (1,) * (a.ndim - 1)) for a in (q,) + others)
    return out if others else out[0]
