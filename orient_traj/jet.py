"""
Third-order jets: values with exact first, second and third derivatives, vectorised.

The interpolation methods are written once on jets of the path parameter, so each gives
its samples and their exact analytic derivatives together (no differencing of samples).

A jet keeps its Taylor coefficients f, f′, f″/2, f‴/6 stacked on a leading axis of
length 4: a product is then the truncated Cauchy product of the coefficients (no binomial
weights), and a bilinear product other than ``*`` (the quaternion product) is the same
Cauchy product with that product (:func:`bilinear`), done on whole arrays.
"""
import numpy as np

ORDERS = 4
_FACTORIALS = (1.0, 1.0, 2.0, 6.0)


class Jet:
    """
    An array ``v`` with its derivatives ``d``, ``dd``, ``ddd`` with respect to one parameter.

    Parameters
    ----------
    v : array_like
        The value.
    d, dd, ddd : array_like, optional
        Its first, second and third derivatives, each of the shape of ``v`` (default zero).

    """

    __slots__ = ('c',)
    # numpy defers to the jet's operators (array * jet is a jet, not an array of objects).
    __array_ufunc__ = None

    def __init__(self, v, d=None, dd=None, ddd=None):
        v = np.asarray(v, dtype=float)
        self.c = np.empty((ORDERS,) + v.shape)
        self.c[0] = v
        for k, value in enumerate((d, dd, ddd), start=1):
            if value is None:
                self.c[k] = 0.0
            elif k == 1:
                self.c[k] = value
            else:
                np.divide(value, _FACTORIALS[k], out=self.c[k])

    @classmethod
    def of(cls, coefficients):
        """Wrap Taylor coefficients (4, ...) as a jet, without copying them."""
        jet = cls.__new__(cls)
        jet.c = coefficients
        return jet

    @property
    def v(self):
        """Return the value."""
        return self.c[0]

    @property
    def d(self):
        """Return the first derivative."""
        return self.c[1]

    @property
    def dd(self):
        """Return the second derivative."""
        return 2.0 * self.c[2]

    @property
    def ddd(self):
        """Return the third derivative."""
        return 6.0 * self.c[3]

    @property
    def ndim(self):
        """Count the axes of the value."""
        return self.c.ndim - 1

    def __getitem__(self, key):
        return Jet.of(self.c[(slice(None),) + (key if isinstance(key, tuple) else (key,))])

    def __neg__(self):
        return Jet.of(-self.c)

    def __add__(self, other):
        if isinstance(other, Jet):
            a, b = _aligned(self, other)
            return Jet.of(a + b)
        other = np.asarray(other, dtype=float)
        c = _widened(self.c, other.ndim)
        out = np.empty((ORDERS,) + np.broadcast_shapes(c.shape[1:], other.shape))
        out[...] = c
        out[0] += other
        return Jet.of(out)

    __radd__ = __add__

    def __sub__(self, other):
        if isinstance(other, Jet):
            a, b = _aligned(self, other)
            return Jet.of(a - b)
        return self + -np.asarray(other, dtype=float)

    def __rsub__(self, other):
        return (-self) + other

    def __mul__(self, other):
        if isinstance(other, Jet):
            return bilinear(self, other, np.multiply)
        other = np.asarray(other, dtype=float)
        return Jet.of(_widened(self.c, other.ndim) * other)

    __rmul__ = __mul__

    def __truediv__(self, other):
        if isinstance(other, Jet):
            return self * reciprocal(other)
        return self * (1.0 / np.asarray(other, dtype=float))

    def chain(self, f, df, ddf, dddf):
        """``g(self)`` given g's value ``f`` and derivatives ``df``, ``ddf``, ``dddf`` there."""
        x1, x2, x3 = self.c[1], self.c[2], self.c[3]
        out = np.empty_like(self.c)
        square = x1 * x1
        out[0] = f
        np.multiply(df, x1, out=out[1])
        np.multiply(df, x2, out=out[2])
        out[2] += ddf * (0.5 * square)
        np.multiply(df, x3, out=out[3])
        out[3] += ddf * (x1 * x2)
        out[3] += dddf * (square * x1 / 6.0)
        return Jet.of(out)


def _widened(c, ndim):
    """Give coefficients ``c`` (4, ...) at least ``ndim`` value axes, new ones in front."""
    extra = ndim - (c.ndim - 1)
    return c.reshape(c.shape[:1] + (1,) * extra + c.shape[1:]) if extra > 0 else c


def _aligned(a, b):
    """Return the coefficients of jets ``a`` and ``b``, with as many value axes each."""
    return _widened(a.c, b.ndim), _widened(b.c, a.ndim)


def bilinear(a, b, product):
    """
    Apply a bilinear ``product`` (``np.multiply``, the quaternion product) to two jets.

    Parameters
    ----------
    a, b : Jet
        The factors (a constant times a jet is the jet's operator: ``jet * array``).
    product : callable
        ``product(x, y)`` of arrays, broadcasting like numpy.

    Returns
    -------
    Jet
        The product with its derivatives (Leibniz's rule).

    """
    x, y = _aligned(a, b)
    out = product(x[0], y)
    out[1:] += product(x[1], y[:3])
    out[2:] += product(x[2], y[:2])
    out[3:] += product(x[3], y[:1])
    return Jet.of(out)


def lift(x):
    """Make a constant a jet (derivatives zero); return a jet unchanged."""
    return x if isinstance(x, Jet) else Jet(x)


def stack(jets):
    """Stack jets (or constants) along a new last axis, as numpy's stack with axis -1."""
    jets = [lift(j) for j in jets]
    ndim = max(j.ndim for j in jets)
    coefficients = [_widened(j.c, ndim) for j in jets]
    shape = np.broadcast_shapes(*(c.shape for c in coefficients))
    return Jet.of(np.stack([np.broadcast_to(c, shape) for c in coefficients], axis=-1))


def concatenate(jets):
    """Join jets of as many value axes along their last axis, like ``np.concatenate``."""
    return Jet.of(np.concatenate([j.c for j in jets], axis=-1))


def reciprocal(x):
    """1 / x."""
    r = 1.0 / x.v
    r2 = r * r
    return x.chain(r, -r2, 2 * r2 * r, -6 * r2 * r2)


def sin(x):
    """Take the sine of a jet."""
    s, c = np.sin(x.v), np.cos(x.v)
    return x.chain(s, c, -s, -c)


def cos(x):
    """Take the cosine of a jet."""
    s, c = np.sin(x.v), np.cos(x.v)
    return x.chain(c, -s, -c, s)


def sqrt(x):
    """√x for x > 0."""
    r = np.sqrt(x.v)
    dr = 0.5 / r
    return x.chain(r, dr, -0.5 * dr / x.v, 0.75 * dr / (x.v * x.v))


def dot(a, b):
    """Sum over the last axis of ``a * b`` for jets, one Cauchy term at a time."""
    x, y = _aligned(a, b)
    shape = np.broadcast_shapes(x.shape[1:-1], y.shape[1:-1])
    out = np.zeros((ORDERS,) + shape)
    for n in range(ORDERS):
        for k in range(n + 1):
            out[n] += np.einsum('...i,...i->...', x[k], y[n - k])
    return Jet.of(out)
