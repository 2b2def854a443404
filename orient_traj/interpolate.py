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

slerp and squad also have closed-form fast paths for plans (:func:`slerp_kinematics`,
:func:`squad_kinematics`) and for quaternions alone (:func:`slerp_samples`,
:func:`squad_samples`), equal to the jets' results to rounding.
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


def _taylor_table(coefficients, signs=(1.0, 1.0, 1.0, 1.0)):
    """
    Rows: the power-series coefficients of a function and of its first three derivatives.

    ``signs`` scales each row (−1 for a derivative in −x).
    """
    table = np.zeros((4, len(coefficients)))
    for m, sign in enumerate(signs):
        derivative = P.polyder(coefficients, m)
        table[m, :len(derivative)] = sign * derivative
    return table


def _coefficients(first, ratio, count):
    """c_0 = first, c_k = ratio(k)·c_(k−1): the first ``count`` coefficients."""
    c = [first]
    for k in range(1, count):
        c.append(c[-1] * ratio(k))
    return np.array(c)


# The scalar functions of the log and the exponential, as power series where their closed
# forms cancel. For unit q = (v, w): log q = v·f(w), f(w) = acos(w)/√(1 − w²) = Σ c_k·x^k in
# x = 1 − w with c_k = c_(k−1)·k/(2k + 1) (from (1 − w²)·f′ = w·f − 1); used for x < 0.1,
# where 16 terms are exact to rounding (derivatives in w: d/dw = −d/dx). For a pure u with
# n = |u|²: exp u = (u·g(n), k(n)), g = sin(√n)/√n and k = cos(√n), series in n used for
# n < 1 (10 terms); one table for both.
_ACOS_RATIO = _taylor_table(_coefficients(1.0, lambda k: k / (2 * k + 1), 16),
                            (1.0, -1.0, 1.0, -1.0))
_SINC_COS = np.concatenate([
    _taylor_table(_coefficients(1.0, lambda k: -1 / ((2 * k) * (2 * k + 1)), 10)),
    _taylor_table(_coefficients(1.0, lambda k: -1 / ((2 * k - 1) * (2 * k)), 10))])


def _series(table, x):
    """
    Evaluate the power series in the rows of ``table`` at ``x``, (rows,) + x.shape.

    One matrix product with the powers of x (every row's terms at once) instead of a Horner
    pass per row; the powers by doubling: x^(m+j) = x^m·x^j for j < m.
    """
    x = np.asarray(x, dtype=float)
    count = table.shape[1]
    powers = np.empty((count, x.size))
    powers[0] = 1.0
    powers[1] = x.reshape(-1)
    m = 2
    while m < count:
        np.multiply(powers[m // 2], powers[m // 2], out=powers[m])
        top = min(2 * m, count)
        np.multiply(powers[m], powers[1:top - m], out=powers[m + 1:top])
        m *= 2
    return _matmul(table, powers).reshape((len(table),) + x.shape)


def _acos_ratio(w):
    """f(w) = acos(w)/√(1 − w²) (f(1) = 1) and its first three derivatives, (4,) + w.shape."""
    near = w > 0.9
    if near.all():
        return _series(_ACOS_RATIO, 1.0 - w)
    f = _series(_ACOS_RATIO, 1.0 - np.where(near, w, 1.0))
    far = ~near
    wf = np.clip(w[far], -1.0, 1.0)
    u = 1.0 - wf * wf
    # u·f^(m+1) = (2m + 1)·w·f^(m) + m²·f^(m−1), with −1 in place of m²·f^(−1).
    g = np.arccos(wf) / np.sqrt(u)
    g1 = (wf * g - 1.0) / u
    g2 = (g + 3.0 * wf * g1) / u
    f[:, far] = g, g1, g2, (4.0 * g1 + 5.0 * wf * g2) / u
    return f


def _sinc_cos(n):
    """
    g(n) = sin(√n)/√n and k(n) = cos(√n) with their first three derivatives, arrays n.

    Returns
    -------
    ndarray, shape (8,) + n.shape
        g, g′, g″, g‴, k, k′, k″, k‴.

    """
    near = n < 1.0
    values = _series(_SINC_COS, np.where(near, n, 0.0))
    if near.all():
        return values
    far = ~near
    m = n[far]
    root = np.sqrt(m)
    g, k = np.sin(root) / root, np.cos(root)
    # 2n·g′ = k − g, then differentiated; k′ = −g/2.
    g1 = (k - g) / (2 * m)
    g2 = -(0.5 * g + 3 * g1) / (2 * m)
    g3 = -(0.5 * g1 + 5 * g2) / (2 * m)
    values[:, far] = g, g1, g2, g3, k, -0.5 * g, -0.5 * g1, -0.5 * g2
    return values


def _exp(u):
    """Exponentiate pure-quaternion jets u (N, 3), exact near 0 through the series."""
    n2 = jet.dot(u, u)
    values = _sinc_cos(n2.v)
    return jet.concatenate([u * n2.chain(*values[:4])[..., None],
                            n2.chain(*values[4:])[..., None]])


def _log(q):
    """Take the log of unit-quaternion jets q (N, 4) as (N, 3) jets, exact near identity."""
    w = q[..., 3]
    return q[..., :3] * w.chain(*_acos_ratio(w.v))[..., None]


def _segment_logs(keys):
    """log(q_i* ⊗ q_{i+1}) of consecutive keys (K, 4) -> (K-1, 3)."""
    return quaternion_log(quaternion_multiply(quaternion_conjugate(keys[:-1]), keys[1:]))


def _slerp_axes(keys):
    """
    Slerp's constants per segment: angle θ, A = q_i and B = q_i ⊗ n.

    With L = log(q_i* ⊗ q_{i+1}) = θ·n: q_i ⊗ exp(h·L) = cos(hθ)·A + sin(hθ)·B.

    Returns
    -------
    angle : ndarray, shape (K-1,)
    a, b : ndarray, shape (K-1, 4)

    """
    logs = _segment_logs(keys)
    norm = np.linalg.norm(logs, axis=-1)
    axis = np.divide(logs, norm[:, None], out=np.zeros_like(logs), where=norm[:, None] > 0)
    b = quaternion_multiply(keys[:-1], np.concatenate([axis, np.zeros((len(axis), 1))], -1))
    return norm, keys[:-1], b


def _slerp_parts(keys, seg, h):
    """
    Write slerp as cos(φ)·A + sin(φ)·B, with A and B constant per segment.

    Products of slerps are then products of scalar jets and of constant quaternions.

    Returns
    -------
    cos, sin : Jet, shape (N, 1)
        cos(φ) and sin(φ), φ = h·θ of each sample's segment.
    a, b : ndarray, shape (K-1, 4)
        A = q_i and B = q_i ⊗ n per segment (index them with ``seg``).

    """
    norm, a, b = _slerp_axes(keys)
    angle = (h * norm[seg])[..., None]
    return jet.cos(angle), jet.sin(angle), a, b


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
    count = q.c.shape[1]
    quats, omega, alpha, jerk = np.empty((count, 4)), *(np.empty((count, 3)) for _ in range(3))
    dots = np.empty(max(count - 1, 0))
    for block in _blocks(count):
        c = np.ascontiguousarray(q.c[:, block].transpose(0, 2, 1))
        for k in range(4):
            quats[block, k] = c[0, k]
        for array, rate in zip((omega, alpha, jerk), _rates(c)):
            for k in range(3):
                array[block, k] = rate[k]
        _neighbour_dots(c[0], quats, block, dots)
    return _continuous(quats, dots), omega, alpha, jerk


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
    if count == 1:
        # Only samples outside [2e-9, 1 − 2e-9] can be within 1e-9 of a whole number.
        ends = np.flatnonzero((scaled < 2e-9) | (scaled > 1 - 2e-9))
        nearest = np.round(scaled[ends])
        snap = np.abs(scaled[ends] - nearest) < 1e-9
        scaled[ends[snap]] = nearest[snap]
        return np.zeros(len(scaled), dtype=np.intp), scaled
    nearest = np.round(scaled)
    off = scaled - nearest
    np.copyto(scaled, nearest, where=np.abs(off, out=off) < 1e-9)
    seg = np.clip(np.floor(scaled).astype(np.intp), 0, count - 1)
    return seg, scaled - seg


# --- The fast paths: closed forms, a block of samples at a time -----------------------------
#
# They run over the samples in blocks of _BLOCK, component-major (one contiguous row per
# component), so that the temporaries of a block stay in the cache where whole (N, 4) arrays
# would go to memory at every step. What is constant per segment enters through one small
# matrix per segment (_Matrices), applied to each run of samples of one segment.

_BLOCK = 8192
# Columns per matrix product: products this small (m·n·k <= 2**18) keep a threaded BLAS to
# one thread, which a busy machine cannot stall waiting for a second one.
_COLUMNS = 2048
# Runs of one segment shorter than this on average are gathered sample by sample.
_RUN = 64


def _matmul(a, b, out=None):
    """Multiply a (K, J) by b (J, B), in products of at most ``_COLUMNS`` columns."""
    out = np.empty((len(a), b.shape[1])) if out is None else out
    for start in range(0, b.shape[1], _COLUMNS):
        part = slice(start, start + _COLUMNS)
        np.matmul(a, b[:, part], out=out[:, part])
    return out


class _Matrices:
    """One (K, J) matrix per segment, to apply to per-sample values (J, B)."""

    def __init__(self, each):
        self.each = np.ascontiguousarray(each)
        count, k, j = self.each.shape
        # Entry (k, j) of every segment as one row (J·K, S), to gather per sample.
        self.rows = np.ascontiguousarray(self.each.transpose(2, 1, 0).reshape(j * k, count))


class _Runs:
    """The samples of a block by segment: runs of one segment where they are long."""

    def __init__(self, seg):
        self.seg = seg
        cuts = np.flatnonzero(seg[1:] != seg[:-1]) + 1
        self.runs = None
        if (len(cuts) + 1) * _RUN <= len(seg):
            starts = np.concatenate([[0], cuts])
            self.lengths = np.diff(np.concatenate([starts, [len(seg)]]))
            self.segments = seg[starts]
            self.runs = list(zip(starts.tolist(), (starts + self.lengths).tolist(),
                                 self.segments.tolist()))

    def gather(self, table):
        """Each sample's column of ``table`` (M, S): (M, B), or (M, 1) for one segment."""
        if table.shape[1] == 1:
            return table
        if self.runs is not None:
            return np.repeat(table[:, self.segments], self.lengths, axis=1)
        return np.take(table, self.seg, axis=1)

    def apply(self, matrices, values):
        """Each sample's segment matrix times its ``values`` (J, B): (K, B)."""
        if self.runs is None:
            j, k = values.shape[0], matrices.each.shape[1]
            gathered = np.take(matrices.rows, self.seg, axis=1).reshape(j, k, -1)
            return np.einsum('jkb,jb->kb', gathered, values)
        out = np.empty((matrices.each.shape[1], values.shape[1]))
        for start, stop, segment in self.runs:
            _matmul(matrices.each[segment], values[:, start:stop], out[:, start:stop])
        return out


def _blockwise(kernel, constants, seg, h, continuous=True):
    """
    Run ``kernel(runs, constants, h)`` -> (q (4, B), rates per unit h (m, 3, B)) by blocks.

    The rates per unit h are ω_h, and α_h, j_h if m = 3 (else they are zero); they are taken
    to time with h's derivatives: ω = ω_h·ḣ, α = α_h·ḣ² + ω_h·ḧ,
    j = j_h·ḣ³ + 3·α_h·ḣ·ḧ + ω_h·h⃛. ``continuous``: make the quaternions sign-continuous.

    Returns
    -------
    quaternions, omega, alpha, jerk : ndarray
        As :func:`kinematics`.

    """
    count = len(h.v)
    steady = not (h.c[2].any() or h.c[3].any())
    quats, omega = np.empty((count, 4)), np.empty((count, 3))
    # Zeros unless written: a constant ω_h under a steady h has α = j = 0.
    alpha, jerk = np.zeros((count, 3)), np.zeros((count, 3))
    dots = np.empty(max(count - 1, 0))
    for block in _blocks(count):
        q, rates = kernel(_Runs(seg[block]), constants, h.c[0, block])
        h1, h2, h3 = h.c[1:, block]
        w1 = rates[0]
        if len(rates) == 3:
            w2, w3 = rates[1] * (h1 * h1), rates[2] * (h1 * h1 * h1)
            if not steady:
                w3 += rates[1] * (6 * h1 * h2) + w1 * (6 * h3)
                w2 += w1 * (2 * h2)
        elif steady:
            w2 = w3 = None
        else:
            w2, w3 = w1 * (2 * h2), w1 * (6 * h3)
        for k in range(4):
            quats[block, k] = q[k]
        for k in range(3):
            np.multiply(w1[k], h1, out=omega[block, k])
            if w2 is not None:
                alpha[block, k], jerk[block, k] = w2[k], w3[k]
        if continuous:
            _neighbour_dots(q, quats, block, dots)
    return (_continuous(quats, dots) if continuous else quats), omega, alpha, jerk


def _blocks(count):
    """Consecutive slices of at most ``_BLOCK`` samples that cover ``range(count)``."""
    return [slice(start, min(start + _BLOCK, count)) for start in range(0, count, _BLOCK)]


def _neighbour_dots(q, quats, block, dots):
    """Write q_i·q_(i−1) for the samples of ``block`` (component-major ``q``) into ``dots``."""
    start, stop = block.start, block.stop
    np.einsum('ij,ij->j', q[:, 1:], q[:, :-1], out=dots[start:stop - 1])
    if start > 0:
        dots[start - 1] = quats[start - 1] @ q[:, 0]


def _continuous(quats, dots):
    """:func:`sign_continuous` of ``quats`` given its neighbours' dot products."""
    if not (dots < 0).any():
        return quats
    flips = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    return quats * flips[:, None]


def _cos_sin(x):
    """
    Return cos x and sin x from t = tan(x/2): (1 − t²)/(1 + t²) and 2t/(1 + t²).

    numpy's tan is vectorised and several times faster than its sin and cos; these forms
    are within 2.3e-16 of them.
    """
    t = np.tan(0.5 * x)
    r = 1.0 / (1.0 + t * t)
    return (1.0 - t * t) * r, (2.0 * r) * t


def _cross(a, b):
    """Cross a × b, the components on the second-to-last axis (..., 3, B), broadcasting."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        np.multiply(a[..., j, :], b[..., k, :], out=out[..., i, :])
        out[..., i, :] -= a[..., k, :] * b[..., j, :]
    return out


def _conjugate_vec(p, q):
    """vec(p ⊗ q*) of component-major quaternions (..., 4, B): q_w·p_v − p_w·q_v − p_v × q_v."""
    pv, qv = p[..., :3, :], q[..., :3, :]
    out = q[..., 3:, :] * pv
    out -= p[..., 3:, :] * qv
    out -= _cross(pv, qv)
    return out


def _rates(c):
    """
    World-frame ω, α, j (3, 3, B) of a component-major quaternion jet c (4, 4, B).

    ω = 2·vec(q′ ⊗ q*), α = 2·vec(q″ ⊗ q*), j = 2·vec(q‴ ⊗ q* + q″ ⊗ q′*) (as
    :func:`kinematics`), with q′ = c1, q″ = 2·c2, q‴ = 6·c3.
    """
    rates = _conjugate_vec(c[1:], c[0])
    rates *= np.array([2.0, 4.0, 12.0])[:, None, None]
    rates[2] += 4 * _conjugate_vec(c[2], c[1])
    return rates


def _world_turns(keys):
    """Each segment's rate per unit h in the world frame: R(q_i)·2·log(q_i*q_{i+1}) (K-1, 3)."""
    turn = 2 * _segment_logs(keys)
    return np.einsum('kij,kj->ki', matrix_from_quaternion(keys[:-1]), turn)


def slerp_kinematics(keys, seg, h):
    """
    Slerp in closed form: the quaternions, and (ω, α, j) = (ḣ, ḧ, h⃛)·R(q_i)·2·log(q_i*q_{i+1}).

    The fast path of :func:`slerp` (same arguments), for plans.

    Returns
    -------
    quaternions, omega, alpha, jerk : ndarray
        As :func:`kinematics`.

    """
    return _blockwise(_slerp_block, _slerp_constants(keys), seg, h, continuous=False)


def _slerp_constants(keys):
    """
    Slerp's constants per segment: θ and ω_h (4, K-1), and A, B as one matrix (4, 2) each.

    q_i ⊗ exp(h·L) = cos(hθ)·A + sin(hθ)·B (:func:`_slerp_axes`).
    """
    theta, a, b = _slerp_axes(keys)
    return (np.concatenate([theta[None], _world_turns(keys).T]),
            _Matrices(np.stack([a, b], axis=-1)))


def _slerp_block(runs, constants, h):
    """Slerp on a block: q (4, B) and its constant ω_h (1, 3, B or 1)."""
    rows, axes = constants
    c = runs.gather(rows)
    return runs.apply(axes, np.stack(_cos_sin(h * c[0]))), c[None, 1:]


def squad_kinematics(keys, seg, h):
    """
    Squad in closed form: its quaternions, ω, α and j (same arguments as :func:`squad`).

    The fast path of :func:`squad` for plans. squad is the slerp of a = slerp(q_i, q_i+1, h)
    and b = slerp(s_i, s_i+1, h) at g = 2h(1−h), which on the unit sphere of quaternions is
    q = w_a·a + w_b·b with w_a = sin((1−g)Ω)/sin Ω, w_b = sin(gΩ)/sin Ω and cos Ω = a·b. a, b
    are cos and sin of hθ times constant quaternions A0, A1 and B0, B1, so q = Σ u_X·X over
    X = A0, A1, B0, B1 with scalar u_X; and vec(q′ ⊗ q*) = Σ (u′_X·u_Y − u′_Y·u_X)·vec(X ⊗ Y*)
    over the pairs X < Y, one constant vector per pair: ω, α and j per unit h are scalar
    jets times constants, and the profile's ḣ, ḧ, h⃛ take them to time (chain rule).

    Returns
    -------
    quaternions, omega, alpha, jerk : ndarray
        As :func:`kinematics`.

    """
    return _blockwise(_squad_block, _squad_constants(keys), seg, h)


# The pairs X < Y of squad's constant quaternions (A0, A1, B0, B1).
_PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))


def _squad_constants(keys):
    """
    Squad's constants per segment, as :func:`_squad_block` and :func:`_squad_values` use them.

    With a = cos(hθa)·A0 + sin(hθa)·A1 and b = cos(hθb)·B0 + sin(hθb)·B1, a·b is a sum of
    the four products of those cosines and sines; the product-to-sum rules make it
    cos(hΔ)·P + sin(hΔ)·Q + cos(hΣ)·R + sin(hΣ)·S with Δ = θa − θb and Σ = θa + θb, whose
    derivatives in h are those of its cosines and sines.

    Returns
    -------
    angles : ndarray, shape (2, K-1)
        θa and θb.
    dot : _Matrices, (4, 4) each
        a·b's Taylor coefficients in h, times (cos hΔ, sin hΔ, cos hΣ, sin hΣ).
    quaternion : _Matrices, (4, 4) each
        The columns A0, A1, B0, B1.
    rates : _Matrices, (9, 24) each
        ω, α, j per unit h, times the products u_n,X·u_m,Y − u_n,Y·u_m,X of the Taylor
        coefficients of the u's, for (n, m) = (1, 0), (2, 0), (3, 0), (2, 1) and the pairs.

    """
    theta_a, a0, a1 = _slerp_axes(keys)
    theta_b, b0, b1 = _slerp_axes(squad_controls(keys))
    p00, p01, p10, p11 = (np.einsum('ij,ij->i', x, y) for x in (a0, a1) for y in (b0, b1))
    cos_part, sin_part = (p00 + p11) / 2, (p10 - p01) / 2
    cos_sum, sin_sum = (p00 - p11) / 2, (p01 + p10) / 2
    dl, sg = theta_a - theta_b, theta_a + theta_b
    # x = cos hΔ·P + sin hΔ·Q has x′ = Δ·(cos hΔ·Q − sin hΔ·P) and x″ = −Δ²·x.
    dot = np.stack([
        np.stack([cos_part, sin_part, cos_sum, sin_sum], -1),
        np.stack([dl * sin_part, -dl * cos_part, sg * sin_sum, -sg * cos_sum], -1),
        np.stack([-dl ** 2 / 2 * cos_part, -dl ** 2 / 2 * sin_part, -sg ** 2 / 2 * cos_sum,
                  -sg ** 2 / 2 * sin_sum], -1),
        np.stack([-dl ** 3 / 6 * sin_part, dl ** 3 / 6 * cos_part, -sg ** 3 / 6 * sin_sum,
                  sg ** 3 / 6 * cos_sum], -1)], axis=1)
    quats = np.stack([a0, a1, b0, b1], axis=-1)
    pairs = np.stack([quaternion_multiply(quats[..., x], quaternion_conjugate(quats[..., y]))
                      [:, :3] for x, y in _PAIRS], axis=-1)
    rates = np.zeros((len(a0), 3, 3, 4, len(_PAIRS)))
    rates[:, 0, :, 0] = 2 * pairs
    rates[:, 1, :, 1] = 4 * pairs
    rates[:, 2, :, 2] = 12 * pairs
    rates[:, 2, :, 3] = 4 * pairs
    return (np.stack([theta_a, theta_b]), _Matrices(dot), _Matrices(quats),
            _Matrices(rates.reshape(len(a0), 9, 4 * len(_PAIRS))))


def _squad_dot(runs, angles, dot, h):
    """cos, sin of hθa and hθb, and the Taylor coefficients of a·b in h (4, B), on a block."""
    theta_a, theta_b = runs.gather(angles)
    ca, sa = _cos_sin(h * theta_a)
    cb, sb = _cos_sin(h * theta_b)
    # cos and sin of hΔ and hΣ by the angle sums.
    cos_cos, sin_sin, sin_cos, cos_sin = ca * cb, sa * sb, sa * cb, ca * sb
    trig = np.stack([cos_cos + sin_sin, sin_cos - cos_sin, cos_cos - sin_sin, sin_cos + cos_sin])
    return (theta_a, ca, sa), (theta_b, cb, sb), runs.apply(dot, trig)


def _squad_block(runs, constants, h):
    """
    Squad on a block of samples: q (4, B) and its world rates per unit h (3, 3, B).

    ``constants`` are :func:`_squad_constants`, ``h`` the local parameter (B,). Rows are
    x, y, z, w and ω, α, j.
    """
    angles, dot, quaternion, rates = constants
    a, b, d = _squad_dot(runs, angles, dot, h)
    d = jet.Jet.of(d)
    # With f(d) = Ω/sin Ω (Ω = acos d): w_b = sin(gΩ)/sin Ω = g·f·G(n) and cos(gΩ) = k(n),
    # n = (gΩ)² = g²·P(d), P = Ω² = f²·(1 − d)(1 + d), P′ = −2f; w_a = cos(gΩ) − d·w_b.
    g = np.empty((2, jet.ORDERS, len(h)))
    g[0, 0] = 2 * h * (1 - h)
    g[0, 1] = 2 - 4 * h
    g[0, 2], g[0, 3] = -2.0, 0.0
    # g² = 4h²(1 − h)², written out: (g0², 2·g0·g1, g1² − 4·g0, −4·g1).
    np.multiply(g[0, 0], g[0, 0], out=g[1, 0])
    np.multiply(g[0, 0], 2 * g[0, 1], out=g[1, 1])
    np.multiply(g[0, 1], g[0, 1], out=g[1, 2])
    g[1, 2] -= 4 * g[0, 0]
    np.multiply(g[0, 1], -4.0, out=g[1, 3])
    f = _acos_ratio(d.v)
    n = jet.Jet.of(g[1]) * d.chain(f[0] * f[0] * ((1.0 - d.v) * (1.0 + d.v)), *(-2 * f[:3]))
    values = _sinc_cos(n.v)
    weight_b = (jet.Jet.of(g[0]) * d.chain(*f)) * n.chain(*values[:4])
    weight_a = n.chain(*values[4:]) - d * weight_b
    u = np.empty((jet.ORDERS, 4, len(h)))
    for x, (theta, cos, sin), out in ((weight_a, a, u[:, :2]), (weight_b, b, u[:, 2:])):
        _turned(x.c, theta, cos, sin, out)
    wedges = np.empty((4, len(_PAIRS), len(h)))
    for k, (x, y) in enumerate(_PAIRS):
        np.multiply(u[1:, x], u[0, y], out=wedges[:3, k])
        wedges[:3, k] -= u[1:, y] * u[0, x]
        np.multiply(u[2, x], u[1, y], out=wedges[3, k])
        wedges[3, k] -= u[2, y] * u[1, x]
    return (runs.apply(quaternion, u[0]),
            runs.apply(rates, wedges.reshape(-1, len(h))).reshape(3, 3, len(h)))


def _turned(x, theta, cos, sin, out):
    """
    Taylor coefficients in h of x·cos(hθ) and x·sin(hθ) into ``out`` (4, 2, B).

    ``x`` (4, B) is a scalar jet, ``theta``, ``cos``, ``sin`` (B,) are θ, cos hθ and sin hθ.
    With P = (x0, x1, x2 − θ²/2·x0, x3 − θ²/2·x1) and Q = (0, θ·x0, θ·x1, θ·x2 − θ³/6·x0)
    they are cos·P − sin·Q and sin·P + cos·Q.
    """
    half, sixth = theta * theta / 2, theta * theta * theta / 6
    p = x.copy()
    p[2:] -= half * x[:2]
    q = np.empty_like(x)
    q[0] = 0.0
    np.multiply(theta, x[:3], out=q[1:])
    q[3] -= sixth * x[0]
    np.multiply(cos, p, out=out[:, 0])
    out[:, 0] -= sin * q
    np.multiply(sin, p, out=out[:, 1])
    out[:, 1] += cos * q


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
        seg, h = np.zeros(len(s), dtype=np.intp), s
    else:
        seg, h = segments(len(keys) - 1, s)
    constants = _slerp_constants(keys)
    return _sampled(lambda runs, block: _slerp_block(runs, constants, h[block])[0], seg)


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
    constants = _squad_constants(keys)
    return _sampled(lambda runs, block: _squad_values(runs, constants, h[block]), seg)


def _sampled(kernel, seg):
    """Collect the quaternions (N, 4) of ``kernel(runs, block)`` (4, B), block by block."""
    out = np.empty((len(seg), 4))
    for block in _blocks(len(seg)):
        q = kernel(_Runs(seg[block]), block)
        for k in range(4):
            out[block, k] = q[k]
    return out


def _squad_values(runs, constants, h):
    """
    Squad's quaternions on a block (4, B), as :func:`_squad_block` without derivatives.

    q = w_a·a + w_b·b with w_b = sin(gΩ)/sin Ω (g where sin Ω = 0), w_a = cos(gΩ) − cos Ω·w_b.
    """
    angles, dot, quaternion, _ = constants
    (_, ca, sa), (_, cb, sb), d = _squad_dot(runs, angles, dot, h)
    d = d[0]
    g = 2 * h * (1 - h)
    omega = np.arccos(np.clip(d, -1.0, 1.0))
    sin_omega = np.sqrt(np.maximum((1.0 - d) * (1.0 + d), 0.0))
    cos, sin = _cos_sin(g * omega)
    weight_b = np.divide(sin, sin_omega, out=g.copy(), where=sin_omega > 0)
    weight_a = cos - d * weight_b
    return runs.apply(quaternion, np.stack([weight_a * ca, weight_a * sa, weight_b * cb,
                                            weight_b * sb]))
