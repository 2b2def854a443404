"""
The five interpolation methods, each vectorised and with its exact analytic derivatives.

Every method takes key orientations and a :class:`~orient_traj.jet.Jet` of the local path
parameter ``h`` per sample (value, dh/dt, d²h/dt², d³h/dt³) with the segment index of each
sample, and returns unit quaternions with the world-frame angular velocity ω = 2·q̇·q*,
acceleration α = dω/dt and jerk j = dα/dt (rad/s, rad/s², rad/s³).

Where α jumps by design (a profile's phase switch, a join of segments), a sample's jerk is
the derivative on the side its α is taken from: a sample on a join belongs to the segment
that begins there (the goal to the last segment), a sample on a phase switch to the phase
that :func:`~orient_traj.timing.path_parameter` gives it.
"""
import numpy as np
from numpy.polynomial import polynomial as P

from orient_traj import jet
from orient_traj.rotations.matrix import (
    matrix_from_quaternion, orthonormality_defect, project_to_rotation,
    quaternion_from_matrix)
from orient_traj.rotations.quaternion import (
    quaternion_conjugate, quaternion_exp, quaternion_log, quaternion_multiply,
    sign_continuous)


def _signed_permutation(matrix):
    """(order, signs) with ``q[..., order] * signs == q @ matrix`` for a signed permutation."""
    order = np.abs(matrix).argmax(axis=0)
    return order, matrix[order, np.arange(len(matrix))]


# q ⊗ u and u ⊗ q for the unit axes u = x, y, z: signed permutations of q.
_TURN_RIGHT = [_signed_permutation(quaternion_multiply(np.eye(4), np.eye(4)[k]))
               for k in range(3)]
_TURN_LEFT = [_signed_permutation(quaternion_multiply(np.eye(4)[k], np.eye(4)))
              for k in range(3)]


def shortest_path(keys):
    """Flip key quaternions (K, 4) so that each is on the near side of the one before."""
    return sign_continuous(np.asarray(keys, dtype=float))


def _qmul(p, q):
    """Hamilton product of quaternion jets, x, y, z, w on the last axis."""
    return jet.bilinear(p, q, quaternion_multiply)


def _taylor_table(coefficients):
    """Coefficients of a power series and of its first three derivatives."""
    return [P.polyder(coefficients, m) for m in range(4)]


def _coefficients(first, ratio, count):
    """c_0 = first, c_k = ratio(k)·c_(k−1): the first ``count`` coefficients."""
    c = [first]
    for k in range(1, count):
        c.append(c[-1] * ratio(k))
    return np.array(c)


# The scalar functions of the log and the exponential, as power series where their closed
# forms cancel. For unit q = (v, w): log q = v·f(w), f(w) = acos(w)/√(1 − w²) = Σ c_k·x^k in
# x = 1 − w with c_k = c_(k−1)·k/(2k + 1) (from (1 − w²)·f′ = w·f − 1); used for x < 0.1,
# where 16 terms are exact to rounding. For a pure u with n = |u|²: exp u = (u·g(n), k(n)),
# g = sin(√n)/√n and k = cos(√n), series in n used for n < 1 (10 terms).
_ACOS_RATIO = _taylor_table(_coefficients(1.0, lambda k: k / (2 * k + 1), 16))
_SINC = _taylor_table(_coefficients(1.0, lambda k: -1 / ((2 * k) * (2 * k + 1)), 10))
_COS = _taylor_table(_coefficients(1.0, lambda k: -1 / ((2 * k - 1) * (2 * k)), 10))


def _series(table, x):
    return [P.polyval(x, c) for c in table]


def _acos_ratio(w):
    """f(w) = acos(w)/√(1 − w²) (f(1) = 1) and its first three derivatives, arrays w."""
    near = w > 0.9
    f, f1, f2, f3 = _series(_ACOS_RATIO, 1.0 - np.where(near, w, 1.0))
    # d/dw = −d/dx.
    f1, f3 = -f1, -f3
    far = ~near
    if far.any():
        wf = np.clip(w[far], -1.0, 1.0)
        u = 1.0 - wf * wf
        # u·f^(m+1) = (2m + 1)·w·f^(m) + m²·f^(m−1), with −1 in place of m²·f^(−1).
        g = np.arccos(wf) / np.sqrt(u)
        g1 = (wf * g - 1.0) / u
        g2 = (g + 3.0 * wf * g1) / u
        f[far], f1[far], f2[far], f3[far] = g, g1, g2, (4.0 * g1 + 5.0 * wf * g2) / u
    return f, f1, f2, f3


def _sinc_cos(n):
    """g(n) = sin(√n)/√n and k(n) = cos(√n) with their first three derivatives, arrays n."""
    near = n < 1.0
    x = np.where(near, n, 0.0)
    g, k = _series(_SINC, x), _series(_COS, x)
    far = ~near
    if far.any():
        m = n[far]
        root = np.sqrt(m)
        gf, kf = np.sin(root) / root, np.cos(root)
        # 2n·g′ = k − g, then differentiated; k′ = −g/2.
        g1 = (kf - gf) / (2 * m)
        g2 = -(0.5 * gf + 3 * g1) / (2 * m)
        g3 = -(0.5 * g1 + 5 * g2) / (2 * m)
        for series, values in ((g, (gf, g1, g2, g3)), (k, (kf, -0.5 * gf, -0.5 * g1, -0.5 * g2))):
            for array, value in zip(series, values):
                array[far] = value
    return g, k


def _exp(u):
    """Exponentiate pure-quaternion jets u (N, 3), exact near 0 through the series."""
    n2 = jet.dot(u, u)
    g, k = _sinc_cos(n2.v)
    return jet.concatenate([u * n2.chain(*g)[..., None], n2.chain(*k)[..., None]])


def _log(q):
    """Take the log of unit-quaternion jets q (N, 4) as (N, 3) jets, exact near identity."""
    w = q[..., 3]
    return q[..., :3] * w.chain(*_acos_ratio(w.v))[..., None]


def _segment_logs(keys):
    """log(q_i* ⊗ q_{i+1}) of consecutive keys (K, 4) -> (K-1, 3)."""
    return quaternion_log(quaternion_multiply(quaternion_conjugate(keys[:-1]), keys[1:]))


def _slerp_parts(keys, seg, h):
    """
    Write slerp as cos(φ)·A + sin(φ)·B, with A and B constant per segment.

    With L = log(q_i* ⊗ q_{i+1}) of length θ and axis n: q_i ⊗ exp(h·L) = cos(hθ)·q_i +
    sin(hθ)·(q_i ⊗ n). Products of slerps are then products of scalar jets and of constant
    quaternions.

    Returns
    -------
    cos, sin : Jet, shape (N, 1)
        cos(φ) and sin(φ), φ = h·θ of each sample's segment.
    a, b : ndarray, shape (K-1, 4)
        A = q_i and B = q_i ⊗ n per segment (index them with ``seg``).

    """
    logs = _segment_logs(keys)
    norm = np.linalg.norm(logs, axis=-1)
    axis = np.divide(logs, norm[:, None], out=np.zeros_like(logs), where=norm[:, None] > 0)
    b = quaternion_multiply(keys[:-1], np.concatenate([axis, np.zeros((len(axis), 1))], -1))
    angle = (h * norm[seg])[..., None]
    return jet.cos(angle), jet.sin(angle), keys[:-1], b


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
        The quaternions with their first, second and third time derivatives.

    """
    cos, sin, a, b = _slerp_parts(keys, seg, h)
    return cos * a[seg] + sin * b[seg]


def lerp(keys, seg, h):
    """Linear interpolation of quaternions, normalised onto the unit sphere (the secant)."""
    # p = a + h·d: |p|² = |a|² + 2h·a·d + h²·|d|² is a scalar jet, and p/|p| = a·r + d·(h·r).
    a = keys[:-1][seg]
    d = (keys[1:] - keys[:-1])[seg]
    aa, ad, dd = (np.einsum('ij,ij->i', x, y) for x, y in ((a, a), (a, d), (d, d)))
    r = jet.reciprocal(jet.sqrt(aa + h * (2 * ad) + (h * h) * dd))
    return r[..., None] * a + (h * r)[..., None] * d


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
    cos_a, sin_a, a0, a1 = _slerp_parts(keys, seg, h)
    cos_b, sin_b, b0, b1 = _slerp_parts(squad_controls(keys), seg, h)
    a = cos_a * a0[seg] + sin_a * a1[seg]
    # a* ⊗ b, term by term: the quaternion products are of constants per segment.
    a0, a1 = quaternion_conjugate(a0), quaternion_conjugate(a1)
    rel = (cos_a * cos_b) * quaternion_multiply(a0, b0)[seg] + \
        (cos_a * sin_b) * quaternion_multiply(a0, b1)[seg] + \
        (sin_a * cos_b) * quaternion_multiply(a1, b0)[seg] + \
        (sin_a * sin_b) * quaternion_multiply(a1, b1)[seg]
    g = h * (1.0 - h) * 2.0
    return _qmul(a, _exp(_log(rel) * g[..., None]))


def lin_euler(angles, seq, seg, h):
    """Linear interpolation of Euler angles (K, 3) in ``seq``, as the paper's LinEuler."""
    a = (1.0 - h)[..., None] * angles[seg] + h[..., None] * angles[seg + 1]
    # Intrinsic sequences turn about the moving axes: q ⊗ e; extrinsic ones: e ⊗ q.
    turns = _TURN_RIGHT if seq.isupper() else _TURN_LEFT
    q = None
    for i, axis in enumerate('xyz'.index(c) for c in seq.lower()):
        half = a[..., i] * 0.5
        cos, sin = jet.cos(half), jet.sin(half)
        if q is None:
            parts = [0.0, 0.0, 0.0, cos]
            parts[axis] = sin
            q = jet.stack(parts)
        else:
            # e = cos + sin·u about a unit axis u: q ⊗ e = cos·q + sin·(q ⊗ u), a signed
            # permutation of q.
            order, signs = turns[axis]
            q = cos[..., None] * q + sin[..., None] * (q[..., order] * signs)
    return q


def kinematics(q):
    """
    Get unit quaternions, ω, α and the jerk (world frame) from a quaternion jet (N, 4).

    Returns
    -------
    quaternions : ndarray, shape (N, 4)
        Sign-continuous.
    omega, alpha, jerk : ndarray, shape (N, 3)
        ω = 2·vec(q̇ ⊗ q*), α = 2·vec(q̈ ⊗ q*) (q̇ ⊗ q̇* is real for unit q, so it adds
        nothing) and j = 2·vec(q⃛ ⊗ q* + q̈ ⊗ q̇*).

    """
    conj = quaternion_conjugate(q.v)
    dq, ddq = q.d, q.dd
    omega = 2 * quaternion_multiply(dq, conj)[:, :3]
    alpha = 2 * quaternion_multiply(ddq, conj)[:, :3]
    jerk = 2 * (quaternion_multiply(q.ddd, conj) +
                quaternion_multiply(ddq, quaternion_conjugate(dq)))[:, :3]
    return sign_continuous(q.v), omega, alpha, jerk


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
    body rate w solves G·w = vee(X − Xᵀ) with S = RᵀM, G = tr(S)·I − S and X = RᵀṀ, and
    ω = R·w. Differentiating that system once and twice (Ṙ = R·[w]×) gives ẇ and ẅ, so
    α = R·ẇ and j = R·(w × ẇ + ẅ).

    Returns
    -------
    quaternions, omega, alpha, jerk : ndarray
        As :func:`kinematics`.
    defect : ndarray, shape (N,)
        ‖MᵀM − I‖ of the raw interpolated matrix: the paper's "collapse", measured.
    det : ndarray, shape (N,)
        det(M) of the raw interpolated matrix.

    """
    mats = matrix_from_quaternion(keys)
    delta = (mats[1:] - mats[:-1])[seg]
    m = mats[seg] + h.v[:, None, None] * delta
    r, _ = project_to_rotation(m)
    rt = np.swapaxes(r, -1, -2)
    s = rt @ m
    g_inv = np.linalg.pinv(_trace_eye(s) - s, rcond=1e-12)
    # Ṁ, M̈, M⃛ are ḣ, ḧ, h⃛ times Δ = M_{i+1} − M_i: X = RᵀṀ = ḣ·D with D = RᵀΔ, and
    # d/dt(Rᵀ·A) = −Ω·RᵀA + RᵀȦ with Ω = [w]×.
    d = rt @ delta
    hd, hdd, hddd = (x[:, None, None] for x in (h.d, h.dd, h.ddd))
    x = hd * d
    w = _matvec(g_inv, _vee_skew(x))
    big_omega = _skew(w)
    omega_d = big_omega @ d
    x_dot = hdd * d - hd * omega_d
    s_dot = x - big_omega @ s
    g_dot = _trace_eye(s_dot) - s_dot
    w_dot = _matvec(g_inv, _vee_skew(x_dot) - _matvec(g_dot, w))
    big_omega_dot = _skew(w_dot)
    x_ddot = hddd * d - 2 * hdd * omega_d - hd * (big_omega_dot @ d - big_omega @ omega_d)
    s_ddot = x_dot - big_omega_dot @ s - big_omega @ s_dot
    g_ddot = _trace_eye(s_ddot) - s_ddot
    w_ddot = _matvec(g_inv, _vee_skew(x_ddot) - 2 * _matvec(g_dot, w_dot) -
                     _matvec(g_ddot, w))
    omega = _matvec(r, w)
    alpha = _matvec(r, w_dot)
    jerk = _matvec(r, np.cross(w, w_dot) + w_ddot)
    quats = sign_continuous(quaternion_from_matrix(r))
    return quats, omega, alpha, jerk, orthonormality_defect(m), np.linalg.det(m)


def _matvec(a, v):
    return np.einsum('nij,nj->ni', a, v)


def _vee_skew(k):
    """vee(K − Kᵀ) of (N, 3, 3) matrices."""
    return _vee(k - np.swapaxes(k, -1, -2))


def _trace_eye(k):
    """tr(K)·I of (N, 3, 3) matrices."""
    return np.trace(k, axis1=-2, axis2=-1)[:, None, None] * np.eye(3)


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
    Slerp in closed form: the quaternions, and (ω, α, j) = (ḣ, ḧ, h⃛)·R(q_i)·2·log(q_i*q_{i+1}).

    The fast path of :func:`slerp` (same arguments), for plans.

    Returns
    -------
    quaternions, omega, alpha, jerk : ndarray
        As :func:`kinematics`.

    """
    turn = 2 * _segment_logs(keys)
    world = np.einsum('kij,kj->ki', matrix_from_quaternion(keys[:-1]), turn)[seg]
    return (_slerp_values(keys, seg, h.v), world * h.d[:, None], world * h.dd[:, None],
            world * h.ddd[:, None])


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
