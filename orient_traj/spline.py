"""
The ``spline`` method: C² in time through every key, with any start state and rest at the goal.

Each segment k is a quintic in the rotation vector of the chart at its first key:
q(t) = q_k ⊗ Exp(p_k(t)), p_k(0) = 0 and p_k(h_k) = Log(q_k* ⊗ q_(k+1)), with h_k its share
of the time. A quintic fixes the value, the rate and the second derivative at both ends, so
the body rates ω_b = J_r(p)·ṗ and their derivative at every key, mapped through the right
Jacobian J_r of SO(3) (and its derivative), are matched on both sides: ω and α are
continuous, the keys are on the path exactly, and ω, α and the jerk are exact (jets of the
polynomials, differentiated through the exponential). At an interior key the body rates are
those of the parabola through it and its neighbours (ω = (h_k·v_in + h_(k−1)·v_out) /
(h_(k−1) + h_k), α = 2·(v_out − v_in) / (h_(k−1) + h_k), v the segments' mean rates); at
the start they are given (rest by default), at the goal zero. One segment at rest at both
ends is p(t) = Log(q_0*q_1)·quintic(t/h): the geodesic.
"""
import numpy as np
from numpy.polynomial import polynomial as P

from orient_traj.interpolate import _cross, _skew
from orient_traj.rotations.matrix import matrix_from_quaternion
from orient_traj.rotations.quaternion import (
    quaternion_conjugate, quaternion_log, quaternion_multiply)

# Below this angle (rad) the Jacobians' coefficients come from their series.
_SMALL = 1e-3
# The chart's scalar functions come from power series in n = θ² below SERIES_BOUND (θ up to
# √10 > π, every turn of a segment), with SERIES_TERMS terms: exact to rounding there.
SERIES_BOUND = 10.0
SERIES_TERMS = 24
# Samples per block of Spline.sample: its temporaries stay in the cache.
BLOCK = 8192


def _inverse_jacobian(phi):
    """J_r(φ)⁻¹ = I + [φ]×/2 + (1/θ² − cot(θ/2)/(2θ))·[φ]×² for rotation vectors (..., 3)."""
    theta = np.linalg.norm(phi, axis=-1)
    small = theta < _SMALL
    t = np.where(small, 1.0, theta)
    # 1/θ² − cot(θ/2)/(2θ): finite up to θ = π and beyond, to 2π.
    d = np.where(small, 1 / 12 + theta * theta / 720, 1 / (t * t) - 1 / (2 * t * np.tan(t / 2)))
    k = _skew(phi)
    return np.eye(3) + 0.5 * k + d[..., None, None] * (k @ k)


def _quintic(turn, h, v0, a0, v1, a1):
    """
    Find p with p(0) = 0, ṗ(0) = v0, p̈(0) = a0, p(h) = turn, ṗ(h) = v1, p̈(h) = a1.

    Coefficients (..., 6, 3) (h (...,), the rest (..., 3)).

    Powers of x = t − t_k on the second-to-last axis, from x⁰.
    """
    h = h[..., None]
    h2, h3 = h * h, h * h * h
    c3 = (20 * turn - (8 * v1 + 12 * v0) * h - (3 * a0 - a1) * h2) / (2 * h3)
    c4 = (-30 * turn + (14 * v1 + 16 * v0) * h + (3 * a0 - 2 * a1) * h2) / (2 * h3 * h)
    c5 = (12 * turn - 6 * (v1 + v0) * h + (a1 - a0) * h2) / (2 * h3 * h2)
    c0 = np.zeros_like(c3)
    return np.stack([c0, v0 + c0, a0 / 2 + c0, c3, c4, c5], axis=-2)


# p^(m)(x) = Σ_j x^j·c_(j+m)·(j+m)!/j!: row j, column (m, k) of the map from the
# coefficients c_k to the power x^j of all four derivatives.
_DERIVATIVES = np.zeros((6, 4, 6))
for _m in range(4):
    for _j in range(6 - _m):
        _DERIVATIVES[_j, _m, _j + _m] = np.prod(np.arange(_j + 1, _j + _m + 1))


def _powers(x, count):
    """Rows x⁰, x¹, ..., of ``x`` (N,): (count, N)."""
    out = np.empty((count, len(x)))
    out[0] = 1.0
    out[1] = x
    for k in range(2, count):
        np.multiply(out[k - 1], x, out=out[k])
    return out


def _polynomial(c, x, seg=None):
    """
    Evaluate p(x) and its first three derivatives in x, components first.

    Parameters
    ----------
    c : ndarray, shape (S, 6, 3)
        Coefficients per segment (powers from x⁰).
    x : ndarray, shape (N,)
        Time into each sample's segment.
    seg : ndarray of int, shape (N,), optional
        Each x's segment (default: all in segment 0). Where it does not decrease (samples
        in time order), each segment is one matrix product.

    Returns
    -------
    list of 4 ndarray, shape (3, N)

    """
    powers = _powers(x, 6)
    # (S, 4 orders · 3 axes, 6 powers): every derivative's coefficients in the power basis.
    maps = np.einsum('jmk,skd->smdj', _DERIVATIVES, c).reshape(len(c), 12, 6)
    if seg is None or len(c) == 1:
        out = maps[0] @ powers
    elif np.all(seg[1:] >= seg[:-1]):
        out = np.empty((12, len(x)))
        bounds = np.searchsorted(seg, np.arange(len(c) + 1))
        for k in np.flatnonzero(bounds[1:] > bounds[:-1]):
            out[:, bounds[k]:bounds[k + 1]] = maps[k] @ powers[:, bounds[k]:bounds[k + 1]]
    else:
        out = np.einsum('jn,nxj->xn', powers, maps[seg])
    return [out[3 * m:3 * m + 3] for m in range(4)]


def _series_table():
    """Power series in n = θ² of the chart's scalar functions and their n-derivatives."""
    from math import factorial
    terms = SERIES_TERMS
    columns = []
    for shift in (1, 2, 3):
        # A = sin θ/θ, b = (1 − cos θ)/θ², c = (θ − sin θ)/θ³: Σ (−n)^k/(2k + shift)!.
        series = np.array([(-1) ** k / factorial(2 * k + shift) for k in range(terms)])
        for order in range(3):
            columns.append(np.pad(P.polyder(series, order), (0, order)))
    # sin(θ/2)/θ and cos(θ/2), for the quaternion.
    columns.append(np.array([(-1) ** k / (2 ** (2 * k + 1) * factorial(2 * k + 1))
                             for k in range(terms)]))
    columns.append(np.array([(-1) ** k / (4 ** k * factorial(2 * k)) for k in range(terms)]))
    return np.stack(columns, axis=-1)


_SERIES = _series_table()
# (terms, the n below which they are exact to rounding), fewer for small turns.
_TERMS = ((10, 0.3), (14, 1.5), (18, 4.0))


def _scalars(n):
    """Compute A, A′, A″, b, b′, b″, c, c′, c″ (in n = θ²), sin(θ/2)/θ, cos(θ/2): (11, N)."""
    near = n < SERIES_BOUND
    x = np.where(near, n, 0.0)
    # As many terms as the largest n needs: the k-th is below n^k/(2k + 1)!, times k² for
    # the second derivative.
    top = float(x.max()) if len(x) else 0.0
    terms = next((k for k, bound in _TERMS if top < bound), SERIES_TERMS)
    out = _SERIES[:terms].T @ _powers(x, terms)
    if not near.all():
        far = ~near
        t = np.sqrt(n[far])
        sn, cs = np.sin(t), np.cos(t)
        t2 = t * t
        out[:, far] = [
            sn / t, (t * cs - sn) / (2 * t2 * t),
            (3 * sn - 3 * t * cs - t2 * sn) / (4 * t2 * t2 * t),
            (1 - cs) / t2, (t * sn - 2 + 2 * cs) / (2 * t2 * t2),
            (t2 * cs - 5 * t * sn + 8 - 8 * cs) / (4 * t2 * t2 * t2),
            (t - sn) / (t2 * t), (3 * sn - 2 * t - t * cs) / (2 * t2 * t2 * t),
            (t2 * sn + 7 * t * cs + 8 * t - 15 * sn) / (4 * t2 * t2 * t2 * t),
            np.sin(t / 2) / t, np.cos(t / 2)]
    return out


def _dot(a, b):
    """Dot products of (3, N) vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _chart_kinematics(phi, d1, d2, d3):
    """
    Exp(φ(t)) in closed form: its quaternion, and ω, α, jerk in the chart's frame.

    ω = J_l(φ)·φ̇ = A·φ̇ + b·(φ × φ̇) + c·(φ·φ̇)·φ with A = sin θ/θ, b = (1 − cos θ)/θ²,
    c = (θ − sin θ)/θ³ (θ = |φ|), differentiated twice by the product and chain rules.

    Parameters
    ----------
    phi, d1, d2, d3 : ndarray, shape (3, N)
        φ and its first three time derivatives, components first.

    Returns
    -------
    quaternions : ndarray, shape (4, N)
    omega, alpha, jerk : ndarray, shape (3, N)

    """
    n = _dot(phi, phi)
    a, a1, a2, b, b1, b2, c, c1, c2, half, cos_half = _scalars(n)
    s = _dot(phi, d1)
    s1 = _dot(d1, d1) + _dot(phi, d2)
    s2 = 3 * _dot(d1, d2) + _dot(phi, d3)
    # n′ = 2s, n″ = 2s′: the time derivatives of the scalar functions.
    n1, n2 = 2 * s, 2 * s1
    n11 = n1 * n1
    da, dda = a1 * n1, a2 * n11 + a1 * n2
    db, ddb = b1 * n1, b2 * n11 + b1 * n2
    dc, ddc = c1 * n1, c2 * n11 + c1 * n2
    x1 = _cross(phi, d1)
    x2 = _cross(phi, d2)
    x3 = _cross(phi, d3) + _cross(d1, d2)
    cs, dcs, ddcs = c * s, dc * s + c * s1, ddc * s + 2 * dc * s1 + c * s2
    omega = a * d1 + b * x1 + cs * phi
    alpha = da * d1 + a * d2 + db * x1 + b * x2 + dcs * phi + cs * d1
    jerk = (dda * d1 + 2 * da * d2 + a * d3 + ddb * x1 + 2 * db * x2 + b * x3 +
            ddcs * phi + 2 * dcs * d1 + cs * d2)
    return np.concatenate([phi * half, cos_half[None]]), omega, alpha, jerk


def _turns(keys):
    """Rotation vectors Log(q_k* ⊗ q_(k+1)) (K-1, 3) and each segment's share of the time."""
    turns = 2 * quaternion_log(quaternion_multiply(quaternion_conjugate(keys[:-1]), keys[1:]))
    angles = np.linalg.norm(turns, axis=-1)
    total = angles.sum()
    share = angles / total if total > 0 else np.full(len(angles), 1 / len(angles))
    fractions = np.concatenate([[0.0], np.cumsum(share)])
    fractions[-1] = 1.0
    return turns, fractions


def _build(turns, fractions, spans, velocity, acceleration):
    """
    Find the segments' coefficients (B, K-1, 6, 3) for each of B spans.

    ``velocity`` and ``acceleration`` (3,) are the start's body rates (per unit of time).
    """
    spans = np.asarray(spans, dtype=float)[:, None]
    h = np.diff(fractions)[None, :] * spans
    count = len(turns)
    shape = (len(spans), count + 1, 3)
    v = np.zeros(shape)
    a = np.zeros(shape)
    v[:, 0] = velocity
    a[:, 0] = acceleration
    if count > 1:
        mean = turns / h[..., None]
        v_in, v_out = mean[:, :-1], mean[:, 1:]
        h_in, h_out = h[:, :-1, None], h[:, 1:, None]
        v[:, 1:-1] = (h_out * v_in + h_in * v_out) / (h_in + h_out)
        a[:, 1:-1] = 2 * (v_out - v_in) / (h_in + h_out)
        # At a segment's end p = turn: ṗ = J_r⁻¹·ω_b, p̈ = J_r⁻¹·(α_b − J̇_r·ṗ), where J̇_r·ṗ
        # is the body α of the chart's motion with p̈ = 0 (found with a jet, exactly).
        inverse = _inverse_jacobian(turns)
        v1 = np.einsum('kij,bkj->bki', inverse, v[:, 1:])
        drift = _body_alpha(np.broadcast_to(turns, v1.shape).reshape(-1, 3),
                            v1.reshape(-1, 3)).reshape(v1.shape)
        a1 = np.einsum('kij,bkj->bki', inverse, a[:, 1:] - drift)
    else:
        # Rest at the goal: ṗ = p̈ = 0 there whatever the turn.
        v1 = a1 = np.zeros((len(spans), 1, 3))
    return _quintic(turns, h, v[:, :-1], a[:, :-1], v1, a1)


def prepare(keys, velocity, acceleration):
    """
    Return what every span of a spline through ``keys`` shares, for :func:`peaks`.

    The turns and time shares of the segments (:func:`_turns`) and the start state in the
    body frame of the first key.
    """
    turns, fractions = _turns(keys)
    start = matrix_from_quaternion(keys[0]).T
    return turns, fractions, start @ velocity, start @ acceleration


def peaks(keys, spans, velocity, acceleration, count=48, exact=True, prepared=None):
    """
    Find the largest ‖ω‖, ‖α‖, ‖j‖ of the spline over each span (on a grid).

    Parameters
    ----------
    keys : ndarray, shape (K, 4)
        The keys, as :class:`Spline` takes them.
    spans : ndarray, shape (B,)
        Candidate durations, s.
    velocity, acceleration : ndarray, shape (3,)
        The start state, parent frame.
    count : int
        Samples per segment.
    exact : bool
        False: the norms of the chart's derivatives ṗ, p̈, p⃛ instead, a cheap estimate
        (‖ω‖ <= ‖ṗ‖; α and j differ by the chart's curvature).
    prepared : tuple, optional
        :func:`prepare` of the same keys and state, to share between calls.

    Returns
    -------
    ndarray, shape (B, 3)

    """
    turns, fractions, body_velocity, body_acceleration = \
        prepare(keys, velocity, acceleration) if prepared is None else prepared
    c = _build(turns, fractions, spans, body_velocity, body_acceleration)
    spans = np.asarray(spans, dtype=float)
    # Every (span, segment) has `count` samples: x (B·S, count), one batched product.
    x = (spans[:, None, None] * np.diff(fractions)[None, :, None]) * \
        np.linspace(0.0, 1.0, count)
    powers = x.reshape(-1, 1, count) ** np.arange(6)[:, None]
    maps = np.einsum('jmk,bskd->bsmdj', _DERIVATIVES, c).reshape(-1, 12, 6)
    rates = (maps @ powers).transpose(1, 0, 2).reshape(4, 3, -1)
    _, omega, alpha, jerk = _chart_kinematics(*rates) if exact else rates
    # Norms do not change with the frame: the chart's own motion is enough.
    return np.stack([np.sqrt(_dot(r, r)).reshape(len(spans), -1).max(axis=1)
                     for r in (omega, alpha, jerk)], axis=-1)


class Spline:
    """
    A C² spline through keys, over [0, span] of its own time.

    Parameters
    ----------
    keys : ndarray, shape (K, 4)
        Unit quaternions on the shortest path, consecutive ones distinct (or all equal).
    span : float
        Its length in time (1 when a profile times it).
    velocity, acceleration : ndarray, shape (3,), optional
        ω and α at the start, parent frame (per unit of its time; default rest).
    prepared : tuple, optional
        :func:`prepare` of the same keys and start state, if it was made already.

    """

    def __init__(self, keys, span, velocity=None, acceleration=None, prepared=None):  # noqa: D107
        self.keys = keys
        if prepared is None:
            zero = np.zeros(3)
            prepared = prepare(keys, zero if velocity is None else velocity,
                               zero if acceleration is None else acceleration)
        turns, fractions, body_velocity, body_acceleration = prepared
        self.knots = fractions * span
        chart = _build(turns, fractions, [span], body_velocity, body_acceleration)[0]
        # J_l(R·φ)·R·φ̇ = R·J_l(φ)·φ̇ and q_k ⊗ Exp(φ) = Exp(R_k·φ) ⊗ q_k: with each segment's
        # polynomial turned into the parent frame, its kinematics are the parent frame's.
        rotations = matrix_from_quaternion(keys[:-1])
        self.coefficients = np.einsum('sij,skj->ski', rotations, chart)

    def locate(self, u):
        """
        Find the segment index and the time into it of each time ``u`` (N,).

        A time within rounding (1e-12 of the span) of a key is in the segment that begins
        there (where the jerk jumps, the sample has that segment's).
        """
        snap = 1e-12 * self.knots[-1]
        seg = np.clip(np.searchsorted(self.knots, u + snap, side='right') - 1, 0,
                      len(self.knots) - 2)
        return seg, u - self.knots[seg]

    def where(self, u):
        """Find each time's segment and its share of that segment's time, in [0, 1]."""
        seg, x = self.locate(u)
        h = np.diff(self.knots)[seg]
        return seg, np.divide(x, h, out=np.zeros_like(x), where=h > 0)

    def sample(self, u, du=None, ddu=None, dddu=None):
        """
        Sample the spline at its times ``u``, given their derivatives in real time.

        Parameters
        ----------
        u : ndarray, shape (N,)
            The spline's time per sample.
        du, ddu, dddu : ndarray, shape (N,), optional
            Its first three derivatives in real time (default 1, 0, 0: the spline's time is
            real time).

        Returns
        -------
        quaternions : ndarray, shape (N, 4)
        omega, alpha, jerk : ndarray, shape (N, 3)
            Parent frame.

        """
        count = len(u)
        if count > BLOCK:
            # A block at a time, so that its dozens of temporaries stay in the cache.
            out = (np.empty((count, 4)), np.empty((count, 3)), np.empty((count, 3)),
                   np.empty((count, 3)))
            for first in range(0, count, BLOCK):
                part = slice(first, first + BLOCK)
                rates = (None,) * 3 if du is None else (du[part], ddu[part], dddu[part])
                for whole, piece in zip(out, self.sample(u[part], *rates)):
                    whole[part] = piece
            return out
        seg, x = self.locate(u)
        p, d1, d2, d3 = _polynomial(self.coefficients, x, seg)
        if du is not None:
            # p(u(t)) by the chain rule.
            u11 = du * du
            d1, d2, d3 = d1 * du, d2 * u11 + d1 * ddu, \
                d3 * (u11 * du) + 3 * d2 * (du * ddu) + d1 * dddu
        local, omega, alpha, jerk = _chart_kinematics(p, d1, d2, d3)
        keys = self.keys[:1] if len(self.keys) == 2 else self.keys[seg]
        return (quaternion_multiply(local.T, keys), omega.T.copy(), alpha.T.copy(),
                jerk.T.copy())


def _body_alpha(p, rate):
    """Body α of q = Exp(p(t)) at p with ṗ = ``rate`` and p̈ = 0 (K, 3)."""
    zero = np.zeros_like(p.T)
    q, _, alpha, _ = _chart_kinematics(p.T, rate.T, zero, zero)
    # The chart's frame is the parent of Exp(p); the body frame is Rᵀ of it.
    return np.einsum('kji,jk->ki', matrix_from_quaternion(q.T), alpha)
