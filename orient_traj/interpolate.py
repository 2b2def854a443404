"""
The five interpolation methods, each vectorised and with its exact analytic derivatives.

Every method takes key orientations and a :class:`~orient_traj.jet.Jet` of the local path
parameter ``h`` per sample (value, dh/dt, d²h/dt²) with the segment index of each sample,
and returns unit quaternions with the world-frame angular velocity ω = 2·q̇·q* and
acceleration α (rad/s, rad/s²).
"""
import numpy as np

from orient_traj import jet
from orient_traj.jet import Jet
from orient_traj.rotations.matrix import (
    matrix_from_quaternion, orthonormality_defect, project_to_rotation,
    quaternion_from_matrix)
from orient_traj.rotations.quaternion import (
    quaternion_conjugate, quaternion_exp, quaternion_log, quaternion_multiply,
    sign_continuous)

_SMALL = 1e-3


def shortest_path(keys):
    """Flip key quaternions (K, 4) so that each is on the near side of the one before."""
    return sign_continuous(np.asarray(keys, dtype=float))


def _qmul(p, q):
    """Hamilton product of jets or arrays with x, y, z, w on the last axis."""
    p, q = jet.lift(p), jet.lift(q)
    px, py, pz, pw = (p[..., i] for i in range(4))
    qx, qy, qz, qw = (q[..., i] for i in range(4))
    return jet.stack([
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
        pw * qw - px * qx - py * qy - pz * qz,
    ])


def _qconj(q):
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def _where(mask, a, b):
    m = mask[..., None] if a.v.ndim > mask.ndim else mask
    return Jet(np.where(m, a.v, b.v), np.where(m, a.d, b.d), np.where(m, a.dd, b.dd))


def _exp_const_axis(h, log):
    """exp(h·L) for a jet h (N,) and constant pure quaternions L (N, 3)."""
    norm = np.linalg.norm(log, axis=-1)
    axis = np.divide(log, norm[:, None], out=np.zeros_like(log), where=norm[:, None] > 0)
    angle = h * norm
    return jet.stack([jet.sin(angle) * axis[:, 0], jet.sin(angle) * axis[:, 1],
                      jet.sin(angle) * axis[:, 2], jet.cos(angle)])


def _exp(u):
    """Exponentiate pure-quaternion jets u (N, 3), exact near 0 through its series."""
    n2 = jet.dot(u, u)
    small = n2.v < _SMALL ** 2
    safe = _where(small, Jet(np.ones_like(n2.v)), n2)
    theta = jet.sqrt(safe)
    exact_sinc, exact_cos = jet.sin(theta) / theta, jet.cos(theta)
    series_sinc = 1.0 - n2 * (1 / 6) + n2 * n2 * (1 / 120)
    series_cos = 1.0 - n2 * 0.5 + n2 * n2 * (1 / 24)
    sinc = _where(small, series_sinc, exact_sinc)
    cos = _where(small, series_cos, exact_cos)
    return jet.stack([u[..., 0] * sinc, u[..., 1] * sinc, u[..., 2] * sinc, cos])


def _log(q):
    """Take the log of unit-quaternion jets q (N, 4) as (N, 3) jets, exact near identity."""
    v = q[..., :3]
    w = q[..., 3]
    n2 = jet.dot(v, v)
    small = (n2.v < _SMALL ** 2) & (w.v > 0)
    safe = _where(small, Jet(np.ones_like(n2.v)), n2)
    n = jet.sqrt(safe)
    exact = jet.arctan2(n, _where(small, Jet(np.ones_like(w.v)), w)) / n
    iw = jet.reciprocal(_where(small, w, Jet(np.ones_like(w.v))))
    iw3 = iw * iw * iw
    # atan2(n, w) / n = 1/w − n²/(3w³) + n⁴/(5w⁵) − …
    series = iw - n2 * iw3 * (1 / 3) + n2 * n2 * iw3 * iw * iw * (1 / 5)
    scale = _where(small, series, exact)
    return jet.stack([v[..., 0] * scale, v[..., 1] * scale, v[..., 2] * scale])


def _slerp_const(a, b_log, h):
    """Return a ⊗ exp(h·L) for a (N, 4) and L = log(a* ⊗ b) (N, 3) constant per sample."""
    return _qmul(a, _exp_const_axis(h, b_log))


def _segment_logs(keys):
    """log(q_i* ⊗ q_{i+1}) of consecutive keys (K, 4) -> (K-1, 3)."""
    return quaternion_log(quaternion_multiply(quaternion_conjugate(keys[:-1]), keys[1:]))


def slerp(keys, seg, h):
    """
    Spherical linear interpolation, piecewise through the keys.

    Parameters
    ----------
    keys : ndarray, shape (K, 4)
        Key quaternions, already on the shortest path (:func:`shortest_path`).
    seg : ndarray of int, shape (N,)
        Segment index of each sample.
    h : Jet, shape (N,)
        Local path parameter in [0, 1] with its time derivatives.

    Returns
    -------
    Jet, shape (N, 4)
        The quaternions with their first and second time derivatives.

    """
    return _slerp_const(keys[seg], _segment_logs(keys)[seg], h)


def lerp(keys, seg, h):
    """Linear interpolation of quaternions, normalised onto the unit sphere (the secant)."""
    p = jet.lift(keys[seg]) * (1.0 - h)[..., None] + jet.lift(keys[seg + 1]) * h[..., None]
    return p * jet.reciprocal(jet.sqrt(jet.dot(p, p)))[..., None]


def squad_controls(keys):
    """
    Compute the paper's control points s_i = q_i·exp(−(log(q_i*q_{i+1}) + log(q_i*q_{i−1}))/4).

    With s_0 = q_0 and s_N = q_N.
    """
    s = keys.copy()
    if len(keys) > 2:
        inv = quaternion_conjugate(keys[1:-1])
        tangent = quaternion_log(quaternion_multiply(inv, keys[2:])) + \
            quaternion_log(quaternion_multiply(inv, keys[:-2]))
        s[1:-1] = quaternion_multiply(keys[1:-1], quaternion_exp(-tangent / 4))
    return s


def squad(keys, seg, h):
    """Squad: slerp(slerp(q_i, q_i+1, h), slerp(s_i, s_i+1, h), 2h(1−h)), C¹ through keys."""
    s = squad_controls(keys)
    a = slerp(keys, seg, h)
    b = _slerp_const(s[seg], _segment_logs(s)[seg], h)
    g = h * (1.0 - h) * 2.0
    return _qmul(a, _exp(_log(_qmul(_qconj(a), b)) * g[..., None]))


def lin_euler(angles, seq, seg, h):
    """Linear interpolation of Euler angles (K, 3) in ``seq``, as the paper's LinEuler."""
    a = jet.lift(angles[seg]) * (1.0 - h)[..., None] + jet.lift(angles[seg + 1]) * h[..., None]
    axes = ['xyz'.index(c) for c in seq.lower()]
    q = None
    for i, axis in enumerate(axes):
        half = a[..., i] * 0.5
        zero = Jet(np.zeros_like(half.v))
        parts = [zero, zero, zero, jet.cos(half)]
        parts[axis] = jet.sin(half)
        e = jet.stack(parts)
        q = e if q is None else (_qmul(q, e) if seq.isupper() else _qmul(e, q))
    return q


def kinematics(q):
    """
    Get unit quaternions, ω and α (world frame) from a quaternion jet (N, 4).

    Returns
    -------
    quaternions : ndarray, shape (N, 4)
        Sign-continuous.
    omega, alpha : ndarray, shape (N, 3)
        ω = 2·vec(q̇ ⊗ q*), α = 2·vec(q̈ ⊗ q*) (the scalar parts vanish for unit q).

    """
    conj = quaternion_conjugate(q.v)
    omega = 2 * quaternion_multiply(q.d, conj)[:, :3]
    alpha = 2 * quaternion_multiply(q.dd, conj)[:, :3]
    return sign_continuous(q.v), omega, alpha


def _vee(k):
    return np.stack([k[..., 2, 1], k[..., 0, 2], k[..., 1, 0]], axis=-1)


def _skew(w):
    z = np.zeros(w.shape[:-1])
    return np.stack([np.stack([z, -w[..., 2], w[..., 1]], -1),
                     np.stack([w[..., 2], z, -w[..., 0]], -1),
                     np.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def lin_matrix(keys, seg, h):
    """
    Element-wise matrix interpolation (the paper's LinMat), published as the nearest rotation.

    The rotation of each sample is the polar factor R of M(h) = M_i(1−h) + M_{i+1}h; its
    body rate w solves (tr(S)·I − S)·w = vee(RᵀṀ − ṀᵀR) with S = RᵀM, and ω = R·w.

    Returns
    -------
    quaternions, omega, alpha : ndarray
        As :func:`kinematics`.
    defect : ndarray, shape (N,)
        ‖MᵀM − I‖ of the raw interpolated matrix: the paper's "collapse", measured.
    det : ndarray, shape (N,)
        det(M) of the raw interpolated matrix.

    """
    mats = matrix_from_quaternion(keys)
    delta = (mats[1:] - mats[:-1])[seg]
    m = mats[seg] + h.v[:, None, None] * delta
    m_dot = h.d[:, None, None] * delta
    m_ddot = h.dd[:, None, None] * delta
    r, _ = project_to_rotation(m)
    rt = np.swapaxes(r, -1, -2)
    s = rt @ m
    eye = np.eye(3)
    g_inv = np.linalg.pinv(np.trace(s, axis1=-2, axis2=-1)[:, None, None] * eye - s,
                           rcond=1e-12)
    x = rt @ m_dot
    w = np.einsum('nij,nj->ni', g_inv, _vee(x - np.swapaxes(x, -1, -2)))
    big_omega = _skew(w)
    x_dot = -big_omega @ x + rt @ m_ddot
    s_dot = x - big_omega @ s
    g_dot = np.trace(s_dot, axis1=-2, axis2=-1)[:, None, None] * eye - s_dot
    k_dot = _vee(x_dot - np.swapaxes(x_dot, -1, -2))
    w_dot = np.einsum('nij,nj->ni', g_inv, k_dot - np.einsum('nij,nj->ni', g_dot, w))
    omega = np.einsum('nij,nj->ni', r, w)
    alpha = np.einsum('nij,nj->ni', r, w_dot)
    quats = sign_continuous(quaternion_from_matrix(r))
    return quats, omega, alpha, orthonormality_defect(m), np.linalg.det(m)


def segments(count, s):
    """
    Return the segment index and local parameter of each global path parameter `s`.

    Every one of the `count` segments gets the same share of [0, 1]; a sample within 1e-9
    of a segment boundary is put exactly on it, so that waypoints are hit exactly.

    """
    scaled = np.asarray(s, dtype=float) * count
    nearest = np.round(scaled)
    scaled = np.where(np.abs(scaled - nearest) < 1e-9, nearest, scaled)
    seg = np.clip(np.floor(scaled).astype(np.intp), 0, count - 1)
    return seg, scaled - seg


def _slerp_weights(keys, seg, h):
    """Slerp weights (sin((1−h)θ), sin(hθ)) / sin θ per sample, lerp's where θ ≈ 0."""
    theta = np.arccos(np.clip(np.einsum('ij,ij->i', keys[:-1], keys[1:]), -1.0, 1.0))[seg]
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-9
    weights = np.sin(np.stack([(1.0 - h) * theta, h * theta], axis=-1))
    weights /= np.where(near, 1.0, sin_theta)[..., None]
    if np.any(near):
        weights = np.where(near[..., None], np.stack([1.0 - h, h], axis=-1), weights)
    return weights


def _slerp_values(keys, seg, h):
    weights = _slerp_weights(keys, seg, h)
    if len(keys) == 2:
        return weights @ keys
    return weights[:, :1] * keys[seg] + weights[:, 1:] * keys[seg + 1]


def slerp_kinematics(keys, seg, h):
    """
    Slerp in closed form: quaternions, ω = ḣ·R(q_i)·2·log(q_i*q_{i+1}) and α = ḧ·(same).

    The fast path of :func:`slerp` (same arguments), for plans.

    Returns
    -------
    quaternions, omega, alpha : ndarray
        As :func:`kinematics`.

    """
    turn = 2 * _segment_logs(keys)
    world = np.einsum('kij,kj->ki', matrix_from_quaternion(keys[:-1]), turn)[seg]
    return _slerp_values(keys, seg, h.v), world * h.d[:, None], world * h.dd[:, None]


def slerp_samples(keys, s):
    """
    Slerp quaternions only (no derivatives): the fast path for plain sampling.

    Parameters
    ----------
    keys : array_like, shape (K, 4)
        Key quaternions x, y, z, w; the shortest way is taken between consecutive keys.
    s : array_like, shape (N,)
        Path parameter in [0, 1]; every segment gets the same share.

    Returns
    -------
    ndarray, shape (N, 4)

    """
    keys = shortest_path(keys)
    s = np.asarray(s, dtype=float)
    if len(keys) == 2:
        # One segment: its angle is a scalar, not gathered per sample.
        return _slerp_values(keys, 0, s)
    return _slerp_values(keys, *segments(len(keys) - 1, s))


def squad_samples(keys, s):
    """
    Squad quaternions only (no derivatives), the paper's formula as :func:`squad`.

    Parameters
    ----------
    keys : array_like, shape (K, 4)
        Key quaternions x, y, z, w, made sign-continuous first.
    s : array_like, shape (N,)
        Path parameter in [0, 1]; every segment gets the same share.

    Returns
    -------
    ndarray, shape (N, 4)

    """
    keys = shortest_path(keys)
    seg, h = segments(len(keys) - 1, s)
    controls = squad_controls(keys)
    a = _slerp_rows(keys, seg, h)
    b = _slerp_rows(controls, seg, h)
    g = 2 * h * (1 - h)
    rel = quaternion_multiply(quaternion_conjugate(a), b)
    return quaternion_multiply(a, quaternion_exp(quaternion_log(rel) * g[:, None]))


def _slerp_rows(keys, seg, h):
    """keys[seg] ⊗ exp(h·log(keys[seg]* ⊗ keys[seg+1])), quaternions only."""
    logs = _segment_logs(keys)
    return quaternion_multiply(keys[seg], quaternion_exp(logs[seg] * h[:, None]))
