"""
Second-order jets: values with exact first and second derivatives, vectorised.

The interpolation methods are written once on jets of the path parameter, so each gives
its samples and their exact analytic derivatives together (no differencing of samples).
"""
import numpy as np


class Jet:
    """An array ``v`` with its derivatives ``d`` and ``dd`` with respect to one parameter."""

    __slots__ = ('v', 'd', 'dd')

    def __init__(self, v, d=None, dd=None):
        self.v = np.asarray(v, dtype=float)
        self.d = np.zeros_like(self.v) if d is None else np.asarray(d, dtype=float)
        self.dd = np.zeros_like(self.v) if dd is None else np.asarray(dd, dtype=float)

    def __getitem__(self, key):
        return Jet(self.v[key], self.d[key], self.dd[key])

    def __neg__(self):
        return Jet(-self.v, -self.d, -self.dd)

    def __add__(self, other):
        other = lift(other)
        return Jet(self.v + other.v, self.d + other.d, self.dd + other.dd)

    __radd__ = __add__

    def __sub__(self, other):
        return self + (-lift(other))

    def __rsub__(self, other):
        return lift(other) - self

    def __mul__(self, other):
        o = lift(other)
        return Jet(self.v * o.v, self.d * o.v + self.v * o.d,
                   self.dd * o.v + 2 * self.d * o.d + self.v * o.dd)

    __rmul__ = __mul__

    def __truediv__(self, other):
        return self * reciprocal(lift(other))

    def chain(self, f, df, ddf):
        """``g(self)`` given g's value ``f``, first ``df`` and second ``ddf`` derivative."""
        return Jet(f, df * self.d, ddf * self.d ** 2 + df * self.dd)


def lift(x):
    """Make a constant a jet (derivatives zero); return a jet unchanged."""
    return x if isinstance(x, Jet) else Jet(x)


def stack(jets, axis=-1):
    """Stack jets along a new axis, like :func:`numpy.stack`."""
    jets = [lift(j) for j in jets]
    return Jet(*(np.stack([getattr(j, a) for j in jets], axis=axis) for a in ('v', 'd', 'dd')))


def reciprocal(x):
    """1 / x."""
    r = 1.0 / x.v
    return x.chain(r, -r * r, 2 * r * r * r)


def sin(x):
    """Take the sine of a jet."""
    s, c = np.sin(x.v), np.cos(x.v)
    return x.chain(s, c, -s)


def cos(x):
    """Take the cosine of a jet."""
    s, c = np.sin(x.v), np.cos(x.v)
    return x.chain(c, -s, -c)


def sqrt(x):
    """√x for x > 0."""
    r = np.sqrt(x.v)
    return x.chain(r, 0.5 / r, -0.25 / (r * x.v))


def arctan2(y, x):
    """atan2(y, x), with both arguments jets."""
    r2 = x.v ** 2 + y.v ** 2
    v = np.arctan2(y.v, x.v)
    # First derivative of atan2: (x dy − y dx) / r²; the second by differentiating that.
    num_d = x.v * y.d - y.v * x.d
    d = num_d / r2
    num_dd = x.v * y.dd - y.v * x.dd
    dr2 = 2 * (x.v * x.d + y.v * y.d)
    dd = num_dd / r2 - num_d * dr2 / r2 ** 2
    return Jet(v, d, dd)


def dot(a, b):
    """Sum over the last axis of ``a * b``."""
    p = lift(a) * lift(b)
    return Jet(p.v.sum(-1), p.d.sum(-1), p.dd.sum(-1))
