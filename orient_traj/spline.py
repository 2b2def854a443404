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
import math

import numpy as np
from numpy.polynomial import polynomial as P

from orient_traj.interpolate import _skew
from orient_traj.rotations.matrix import matrix_from_quaternion
from orient_traj.rotations.quaternion import (
    quaternion_conjugate, quaternion_log, quaternion_multiply)

# Below this angle (rad) the Jacobians' coefficients come from their series.
_SMALL = 1e-3
# The chart's scalar functions come from power series in n = θ² below SERIES_BOUND (θ up to
# √10 > π, every turn of a segment), with SERIES_TERMS terms: the same to the last bit as
# any more there.
SERIES_BOUND = 10.0
SERIES_TERMS = 17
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


# _quintic over h = 1 as a matrix: its coefficients (6,) of turn, v0, a0, v1 and a1.
_UNIT_QUINTIC = np.array([[0, 0, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 0.5, 0, 0],
                          [10, -6, -1.5, -4, 0.5], [-15, 8, 1.5, 7, -1], [6, -3, -0.5, -3, 0.5]])


# The powers of a polynomial's coefficients, x⁰ to x⁵.
_POWERS = np.arange(6)
# p^(m)(x) = Σ_j x^j·c_(j+m)·(j+m)!/j!: row (m, j), column k of the map from the
# coefficients c_k to the power x^j of all four derivatives.
_ORDERS = np.zeros((4, 6, 6))
for _m in range(4):
    for _j in range(6 - _m):
        _ORDERS[_m, _j, _j + _m] = np.prod(np.arange(_j + 1, _j + _m + 1))
_DERIVATIVES = _ORDERS.reshape(24, 6)


def _maps(c):
    """Map powers x⁰..x⁵ to every derivative of coefficients ``c`` (S, 6, 3): (S, 12, 6)."""
    count = len(c)
    return (_DERIVATIVES @ c).reshape(count, 4, 6, 3).transpose(0, 1, 3, 2).reshape(
        count, 12, 6)


def _powers(x, count):
    """Rows x⁰, x¹, ..., of ``x`` (N,): (count, N)."""
    out = np.empty((count, len(x)))
    out[0] = 1.0
    out[1] = x
    for k in range(2, count):
        np.multiply(out[k - 1], x, out=out[k])
    return out


def _polynomial(maps, x, seg=None):
    """
    Evaluate p(x) and its first three derivatives in x, components first.

    Parameters
    ----------
    maps : ndarray, shape (S, 12, 6)
        :func:`_maps` of each segment's coefficients.
    x : ndarray, shape (N,)
        Time into each sample's segment.
    seg : ndarray of int, shape (N,), optional
        Each x's segment (default: all in segment 0). Where it does not decrease (samples
        in time order), each segment is one matrix product.

    Returns
    -------
    ndarray, shape (4, 3, N)
        p, ṗ, p̈, p⃛.

    """
    powers = _powers(x, 6)
    if seg is None or len(maps) == 1:
        out = maps[0] @ powers
    elif np.all(seg[1:] >= seg[:-1]):
        out = np.empty((12, len(x)))
        bounds = np.searchsorted(seg, np.arange(len(maps) + 1))
        for k in np.flatnonzero(bounds[1:] > bounds[:-1]):
            out[:, bounds[k]:bounds[k + 1]] = maps[k] @ powers[:, bounds[k]:bounds[k + 1]]
    else:
        out = np.einsum('jn,nxj->xn', powers, maps[seg])
    return out.reshape(4, 3, len(x))


def _series_table():
    """Power series in n = θ² of the chart's scalar functions and their n-derivatives."""
    from math import factorial
    terms = SERIES_TERMS
    columns = []
    for order in range(3):
        # A = sin θ/θ, b = (1 − cos θ)/θ², c = (θ − sin θ)/θ³: Σ (−n)^k/(2k + shift)!.
        for shift in (1, 2, 3):
            series = np.array([(-1) ** k / factorial(2 * k + shift) for k in range(terms)])
            columns.append(np.pad(P.polyder(series, order), (0, order)))
    # sin(θ/2)/θ and cos(θ/2), for the quaternion.
    columns.append(np.array([(-1) ** k / (2 ** (2 * k + 1) * factorial(2 * k + 1))
                             for k in range(terms)]))
    columns.append(np.array([(-1) ** k / (4 ** k * factorial(2 * k)) for k in range(terms)]))
    # Zeros up to a multiple of 3 terms, for the blocks of powers of _scalars.
    return np.pad(np.array(columns), ((0, 0), (0, -terms % 3)))


# Rows: the functions, columns: the powers of n.
_SERIES = _series_table()
# (terms, the n below which they are as exact as SERIES_TERMS), fewer for small turns.
_TERMS = ((10, 1.5), (12, 4.0), (14, 6.0))


def _scalars(n, rows=11):
    """
    Compute A, b, c, A′, b′, c′, A″, b″, c″ (in n = θ²), sin(θ/2)/θ, cos(θ/2): (rows, N).

    The first ``rows`` of them (9: without the quaternion's two).
    """
    top = float(n.max()) if len(n) else 0.0
    near = None if top < SERIES_BOUND else n < SERIES_BOUND
    x = n
    if near is not None:
        x = np.where(near, n, 0.0)
        top = float(x.max())
    terms = SERIES_TERMS
    for count, bound in _TERMS:
        if top < bound:
            terms = count
            break
    # x^(k·w + j) = (x^w)^k·x^j for k < 3, j < w: fewer products than x, x², x³, ...
    width = -(-terms // 3)
    inner = _powers(x, width + 1)
    outer = np.empty((3, len(x)))
    outer[0] = 1.0
    outer[1] = inner[-1]
    np.multiply(inner[-1], inner[-1], out=outer[2])
    out = _SERIES[:rows, :3 * width] @ (outer[:, None] * inner[None, :-1]).reshape(
        3 * width, len(x))
    if near is not None:
        far = ~near
        t = np.sqrt(n[far])
        sn, cs = np.sin(t), np.cos(t)
        t2 = t * t
        out[:, far] = [
            sn / t, (1 - cs) / t2, (t - sn) / (t2 * t),
            (t * cs - sn) / (2 * t2 * t), (t * sn - 2 + 2 * cs) / (2 * t2 * t2),
            (3 * sn - 2 * t - t * cs) / (2 * t2 * t2 * t),
            (3 * sn - 3 * t * cs - t2 * sn) / (4 * t2 * t2 * t),
            (t2 * cs - 5 * t * sn + 8 - 8 * cs) / (4 * t2 * t2 * t2),
            (t2 * sn + 7 * t * cs + 8 * t - 15 * sn) / (4 * t2 * t2 * t2 * t),
            np.sin(t / 2) / t, np.cos(t / 2)][:rows]
    return out


# The binomial weights of a first derivative in the first and second derivatives of a product.
_ONCE_TWICE = np.array([[1.0], [2.0]])


def _chart_kinematics(rates, quaternion=True):
    """
    Exp(φ(t)) in closed form: its quaternion, and ω, α, jerk in the chart's frame.

    ω = J_l(φ)·φ̇ = A·φ̇ + b·(φ × φ̇) + c·(φ·φ̇)·φ with A = sin θ/θ, b = (1 − cos θ)/θ²,
    c = (θ − sin θ)/θ³ (θ = |φ|), differentiated twice by the product and chain rules.

    Parameters
    ----------
    rates : ndarray, shape (4, 3, N)
        φ and its first three time derivatives, components first.
    quaternion : bool
        False: no quaternion (None in its place).

    Returns
    -------
    quaternions : ndarray, shape (4, N)
    motion : ndarray, shape (3, 3, N)
        ω, α, jerk.

    """
    phi, d1 = rates[0], rates[1]
    # Every dot product at once: φ·(φ, φ̇, φ̈, φ⃛) and φ̇·(φ̇, φ̈).
    square = rates * phi
    n, s, phi_d2, phi_d3 = square[:, 0] + square[:, 1] + square[:, 2]
    square = rates[1:3] * d1
    d11, d12 = square[:, 0] + square[:, 1] + square[:, 2]
    f = _scalars(n, 11 if quaternion else 9)
    s1 = d11 + phi_d2
    s2 = 3 * d12 + phi_d3
    # n′ = 2s, n″ = 2s′: the time derivatives of A, b, c (order, function, N).
    n1 = 2 * s
    jets = np.empty((3,) + f[:3].shape)
    jets[0] = f[:3]
    np.multiply(f[3:6], n1, out=jets[1])
    np.multiply(f[6:9], n1 * n1, out=jets[2])
    jets[2] += f[3:6] * (2 * s1)
    (a, b, c), (da, db, _), (dda, ddb, _) = jets
    # c·s, d(c·s)/dt, d²(c·s)/dt² by Leibniz's rule.
    first, second = jets[:, 2] * s, jets[:2, 2] * s1
    cs = first[0]
    dcs = first[1] + second[0]
    ddcs = first[2] + 2 * second[1] + c * s2
    # φ × φ̇, φ × φ̈, φ × φ⃛ + φ̇ × φ̈ (the rates of φ × φ̇): component i is
    # l_(i+1)·r_(i+2) − l_(i+2)·r_(i+1) of each pair l × r. With the components cycled
    # (x, y, z, x, y), those of i + 1 and i + 2 are slices: no gathers, which cost several
    # times as much on the thousands of samples of a plan.
    cycled = np.concatenate([rates, rates[:, :2]], axis=1)
    cross = cycled[0, 1:4] * cycled[1:4, 2:5]
    cross -= cycled[0, 2:5] * cycled[1:4, 1:4]
    rest = cycled[1, 1:4] * cycled[2, 2:5]
    rest -= cycled[1, 2:5] * cycled[2, 1:4]
    cross[2] += rest
    # ω = A·φ̇ + b·(φ × φ̇) + c·s·φ, and its two derivatives by Leibniz's rule: each term's
    # function times the vector's rates (ω, α, j), its derivative times them once and twice
    # (α, j), its second derivative times the vector (j).
    motion = a * rates[1:4]
    motion += b * cross
    motion += cs * rates[:3]
    motion[1:] += (da * _ONCE_TWICE)[:, None] * rates[1:3]
    motion[1:] += (db * _ONCE_TWICE)[:, None] * cross[:2]
    motion[1:] += (dcs * _ONCE_TWICE)[:, None] * rates[:2]
    motion[2] += dda * d1
    motion[2] += ddb * cross[0]
    motion[2] += ddcs * phi
    if not quaternion:
        return None, motion
    return np.concatenate([phi * f[9], f[10:11]]), motion


def _turns(keys):
    """Rotation vectors Log(q_k* ⊗ q_(k+1)) (K-1, 3) and each segment's share of the time."""
    turns = 2 * quaternion_log(quaternion_multiply(quaternion_conjugate(keys[:-1]), keys[1:]))
    angles = np.linalg.norm(turns, axis=-1)
    total = angles.sum()
    share = angles / total if total > 0 else np.full(len(angles), 1 / len(angles))
    fractions = np.concatenate([[0.0], np.cumsum(share)])
    fractions[-1] = 1.0
    return turns, fractions


def _one_turn(p, q):
    """
    Find the turn Log(p* ⊗ q) (1, 3), p's rotation matrix (1, 3, 3) and the angle of two keys.

    As :func:`_turns` and :func:`~orient_traj.rotations.matrix.matrix_from_quaternion` find
    them, in floats: a replan's one segment without their steps on arrays.
    """
    px, py, pz, pw = p.tolist()
    qx, qy, qz, qw = q.tolist()
    x = pw * qx - px * qw - py * qz + pz * qy
    y = pw * qy + px * qz - py * qw - pz * qx
    z = pw * qz - px * qy + py * qx - pz * qw
    w = pw * qw + px * qx + py * qy + pz * qz
    norm = math.sqrt(x * x + y * y + z * z)
    scale = math.atan2(norm, w) / norm if norm > 1e-12 else 1.0 / (w if w != 0 else 1)
    xx, yy, zz = px * px, py * py, pz * pz
    xy, xz, yz = px * py, px * pz, py * pz
    wx, wy, wz = pw * px, pw * py, pw * pz
    rotation = [[1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)],
                [2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)],
                [2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)]]
    return (np.array([[2 * (x * scale), 2 * (y * scale), 2 * (z * scale)]]),
            np.array([rotation]), 2 * (norm * scale))


def _key_rates(turns, shares):
    """
    Find the rates at every key but the start over a span of 1.

    Returns the body rates ω, α at the interior keys (K-2, 3) and the chart's ṗ, p̈ at each
    segment's end (K-1, 3). Over a span T they are these over T (ω, ṗ) and T² (α, p̈): the
    parabola through a key and its neighbours scales so, and so does the chart's drift
    J̇_r·ṗ, quadratic in ṗ.
    """
    if len(turns) == 1:
        # Rest at the goal: ṗ = p̈ = 0 there whatever the turn.
        none, zero = np.zeros((0, 3)), np.zeros((1, 3))
        return none, none, zero, zero
    h = shares[:, None]
    mean = turns / h
    v_in, v_out = mean[:-1], mean[1:]
    h_in, h_out = h[:-1], h[1:]
    velocity = (h_out * v_in + h_in * v_out) / (h_in + h_out)
    acceleration = 2 * (v_out - v_in) / (h_in + h_out)
    # At a segment's end p = turn: ṗ = J_r⁻¹·ω_b, p̈ = J_r⁻¹·(α_b − J̇_r·ṗ), where J̇_r·ṗ
    # is the body α of the chart's motion with p̈ = 0 (found with a jet, exactly).
    rest = np.zeros((1, 3))
    inverse = _inverse_jacobian(turns)
    end_velocity = np.einsum('kij,kj->ki', inverse, np.concatenate([velocity, rest]))
    end_acceleration = np.einsum('kij,kj->ki', inverse, np.concatenate([acceleration, rest]) -
                                 _body_alpha(turns, end_velocity))
    return velocity, acceleration, end_velocity, end_acceleration


class Chart:
    """
    What every span of a spline through ``keys`` from one start state shares.

    Made by :func:`prepare`, for :class:`Spline` and :func:`peaks`. In τ = x/h_k, its share
    of the time, segment k over a span T is P0_k(τ) + T·P1_k(τ) + T²·P2_k(τ): P0 turns it
    and matches the rates at the keys after the start (over T and T² as the span changes,
    so fixed in τ), P1 and P2 (the first segment's alone) carry the start's ω and α.

    Attributes
    ----------
    turns : ndarray, shape (K-1, 3)
        Each segment's rotation vector, in the frame of its first key.
    angles : ndarray, shape (K-1,)
        Their angles, rad.
    fractions : ndarray, shape (K,)
        The keys' shares of the span, from 0 to 1.
    rotations : ndarray, shape (K-1, 3, 3)
        The rotation matrices of the segments' first keys.
    velocity, acceleration : ndarray, shape (3,)
        The start state in the body frame of the first key.

    """

    def __init__(self, keys, velocity, acceleration):  # noqa: D107
        if len(keys) == 2:
            self.turns, self.rotations, angle = _one_turn(keys[0], keys[1])
            self.angles, self.fractions = np.array([angle]), np.array([0.0, 1.0])
            self._shares = np.ones(1)
            # Rest at the goal: P0 is the turn's quintic.
            self._fixed = _UNIT_QUINTIC[:, :1] * self.turns[:, None]
        else:
            self.turns, self.fractions = _turns(keys)
            self.angles = np.linalg.norm(self.turns, axis=-1)
            self.rotations = matrix_from_quaternion(keys[:-1])
            self._shares = np.diff(self.fractions)
            velocity_in, acceleration_in, velocity_end, acceleration_end = \
                _key_rates(self.turns, self._shares)
            h = self._shares[:, None]
            none = np.zeros((1, 3))
            self._fixed = _UNIT_QUINTIC @ np.stack([
                self.turns, np.concatenate([none, velocity_in]) * h,
                np.concatenate([none, acceleration_in]) * (h * h), velocity_end * h,
                acceleration_end * (h * h)], axis=1)
        start = self.rotations[0].T
        self.velocity, self.acceleration = start @ velocity, start @ acceleration
        share = self._shares[0]
        self._start = _UNIT_QUINTIC.T[1:3, :, None] * np.array(
            [share * self.velocity, share * share * self.acceleration])[:, None]
        self._grids = {}

    def coefficients(self, span):
        """Find the segments' polynomials (K-1, 6, 3) in their charts over ``span``."""
        tau = self._fixed.copy()
        tau[0] += span * self._start[0] + (span * span) * self._start[1]
        return tau / ((self._shares * span)[:, None] ** _POWERS)[..., None]

    def grid(self, count, exact=True, between=False):
        """
        Return what the peaks over any span share, on ``count`` samples a segment.

        The first segment's derivatives in time over a span T are (s·T)^(−m)·(P0 + T·P1 +
        T²·P2)^(m) in τ (s its share of the span): fixed arrays (4, 3, 3, count) (order,
        axis, part, sample), and the powers s^(−m) (4, 1, 1). The other segments do not depend
        on the start: their peaks over a span of 1 (3,) (or None), as :func:`peaks` finds
        them.
        """
        key = (count, exact, between)
        if key not in self._grids:
            powers = _powers(np.linspace(0.0, 1.0, count), 6)
            parts = np.concatenate([self._fixed[:1], self._start])
            table = (_maps(parts) @ powers).reshape(3, 4, 3, count)
            rest = None
            if len(self.turns) > 1:
                # In time over a span of 1: h_k^(−m) times the τ-derivatives.
                rates = (_maps(self._fixed[1:]) @ powers).reshape(-1, 4, 3, count) * \
                    (self._shares[1:, None] ** -np.arange(4.0))[..., None, None]
                rest = _peaks(rates.transpose(1, 2, 0, 3), exact, between).max(axis=0)
            self._grids[key] = (np.ascontiguousarray(table.transpose(1, 2, 0, 3)),
                                (self._shares[0] ** -np.arange(4.0))[:, None, None], rest)
        return self._grids[key]


# The powers of T in the weights of :func:`peaks` (order, 1, part): i − m.
_EXPONENTS = np.arange(3.0) - np.arange(4.0)[:, None, None]


def _peaks(rates, exact, between=False):
    """
    Find the largest ‖ω‖, ‖α‖, ‖j‖ (B, 3) of B runs of samples of p and its rates (4, 3, B, N).

    ``exact`` False: those of ṗ, p̈, p⃛; ``between``: see :func:`_largest`.
    """
    shape = rates.shape
    rates = rates.reshape(4, 3, -1)
    motion = _chart_kinematics(rates, quaternion=False)[1] if exact else rates[1:]
    square = motion * motion
    square = (square[:, 0] + square[:, 1] + square[:, 2]).reshape(3, *shape[2:])
    return np.sqrt(_largest(square, between)).T


def _largest(runs, between):
    """
    Find the largest of each run of samples (..., N), N >= 3.

    ``between``: the largest of the samples and of the tops of the parabolas through every
    three neighbours whose top is between the outer two, a peak between the samples (never
    below the largest sample). Every local peak is caught, near ones of equal height too.
    """
    top = runs.max(axis=-1)
    if not between:
        return top
    left, middle, right = runs[..., :-2], runs[..., 1:-1], runs[..., 2:]
    bend = 2 * middle - left - right
    rise = right - left
    # The top of y = m + rise·x/2 − bend·x²/2 is at x = rise/(2·bend), within (−1, 1).
    lift = np.divide(rise * rise, 8 * bend, out=np.zeros_like(bend),
                     where=np.abs(rise) < 2 * bend)
    return np.maximum(top, (middle + lift).max(axis=-1))


def prepare(keys, velocity, acceleration):
    """Return what every span of a spline through ``keys`` shares: its :class:`Chart`."""
    return Chart(keys, velocity, acceleration)


def peaks(keys, spans, velocity, acceleration, count=48, exact=True, prepared=None, *,
          between=False):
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
    prepared : Chart, optional
        :func:`prepare` of the same keys and state, to share between calls.
    between : bool, keyword-only
        Each largest norm inside a segment raised to the top of the parabola through its
        sample and the two beside it: the peak between the samples, closely (error of the
        order of the spacing cubed, not squared).

    Returns
    -------
    ndarray, shape (B, 3)

    """
    chart = prepare(keys, velocity, acceleration) if prepared is None else prepared
    table, scale, rest = chart.grid(count, exact, between)
    spans = np.asarray(spans, dtype=float)
    # (order, span, part): (s·T)^(−m)·T^i, the weights of the parts' derivatives.
    weights = spans[:, None] ** _EXPONENTS * scale
    # Norms do not change with the frame: the chart's own motion is enough.
    top = _peaks(weights[:, None] @ table, exact, between)
    if rest is not None:
        top = np.maximum(top, rest / spans[:, None] ** np.arange(1.0, 4.0))
    return top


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
    prepared : Chart, optional
        :func:`prepare` of the same keys and start state, if it was made already.

    """

    def __init__(self, keys, span, velocity=None, acceleration=None, prepared=None):  # noqa: D107
        self.keys = keys
        if prepared is None:
            zero = np.zeros(3)
            prepared = prepare(keys, zero if velocity is None else velocity,
                               zero if acceleration is None else acceleration)
        self.knots = prepared.fractions * span
        # J_l(R·φ)·R·φ̇ = R·J_l(φ)·φ̇ and q_k ⊗ Exp(φ) = Exp(R_k·φ) ⊗ q_k: with each segment's
        # polynomial turned into the parent frame, its kinematics are the parent frame's.
        self.coefficients = prepared.coefficients(span) @ prepared.rotations.transpose(0, 2, 1)
        self._maps = _maps(self.coefficients)
        # Exp(φ) ⊗ q_0 is linear in Exp(φ): the rows of the product's matrix.
        x, y, z, w = keys[0]
        self._product = np.array([[w, -z, y, -x], [z, w, -x, -y], [-y, x, w, -z],
                                  [x, y, z, w]])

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
        if len(self._maps) == 1 and self.knots[-1] > 0:
            return np.zeros(len(u), dtype=np.intp), u / self.knots[-1]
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
                chain = (None,) * 3 if du is None else (du[part], ddu[part], dddu[part])
                for whole, piece in zip(out, self.sample(u[part], *chain)):
                    whole[part] = piece
            return out
        # One segment begins at 0: the time into it is u.
        seg, x = (None, u) if len(self._maps) == 1 else self.locate(u)
        rates = _polynomial(self._maps, x, seg)
        if du is not None:
            # p(u(t)) by the chain rule.
            p, d1, d2, d3 = rates
            u11 = du * du
            rates = np.stack([p, d1 * du, d2 * u11 + d1 * ddu,
                              d3 * (u11 * du) + 3 * d2 * (du * ddu) + d1 * dddu])
        local, motion = _chart_kinematics(rates)
        q = local.T @ self._product if seg is None else \
            quaternion_multiply(local.T, self.keys[seg])
        motion = motion.transpose(0, 2, 1).copy()
        return q, motion[0], motion[1], motion[2]


def _body_alpha(p, rate):
    """Body α of q = Exp(p(t)) at p with ṗ = ``rate`` and p̈ = 0 (K, 3)."""
    rates = np.zeros((4,) + p.T.shape)
    rates[0], rates[1] = p.T, rate.T
    q, motion = _chart_kinematics(rates)
    # The chart's frame is the parent of Exp(p); the body frame is Rᵀ of it.
    return np.einsum('kji,jk->ki', matrix_from_quaternion(q.T), motion[1])
