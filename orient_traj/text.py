"""Orientation text: parse and format ``kind(v1, ...)``, with safe arithmetic over ``pi``."""
import math
import re
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from orient_traj.errors import brief, fail, ONE_LINE, OrientationError, real_array, warn
from orient_traj.rotations.kinds import (
    _matrices_to_quaternion, from_quaternion, Kind, parse_kind, to_quaternion)
from orient_traj.rotations.matrix import ORTHONORMAL_LIMIT

MAX_TEXT = 2000
MAX_DEPTH = 32
_CALL = re.compile(r'^\s*([A-Za-z_][A-Za-z0-9_]*)\s*\((.*)\)\s*$', re.DOTALL)
_LIST = re.compile(r'^\s*([A-Za-z_][A-Za-z0-9_]*)\s*:\s*\[(.*)\]\s*$', re.DOTALL)
_TOKEN = re.compile(
    r'\s*(?:(\d+\.?\d*(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?)|([A-Za-z_]\w*)|(\S))')


class Orientation(NamedTuple):
    """A parsed orientation: how it was written, and what rotation it is."""

    kind: Kind
    values: np.ndarray       # as written, angles in radians
    quaternion: np.ndarray   # (4,) unit, x, y, z, w
    position: np.ndarray     # (3,) translation of a 4×4 matrix, else zeros
    moved: float             # how far orthonormalization moved a matrix (else 0)


class _Expression:
    """Recursive-descent evaluator of ``+ - * / ( )`` over numbers and ``pi``; no eval."""

    def __init__(self, text, name):
        self.name = name
        self.text = text
        self.tokens: list[float | str] = []
        for match in _TOKEN.finditer(text):
            number, word, other = match.groups()
            if word is not None and word != 'pi':
                self._error(f'unknown name {word!r}')
            if other is not None and other not in '+-*/()':
                self._error(f'unexpected {other!r}')
            if number is not None:
                self.tokens.append(float(number))
            elif word is not None:
                self.tokens.append(math.pi)
            elif other is not None:
                self.tokens.append(other)
        self.pos = 0

    def _error(self, what):
        fail(self.name, 'each value must be arithmetic over numbers and pi (+ - * / ( ))',
             f'{what} in {self.text.strip()!r}')

    def _peek(self):
        return self.tokens[self.pos] if self.pos < len(self.tokens) else None

    def _next(self):
        token = self._peek()
        self.pos += 1
        return token

    def value(self):
        if not self.tokens:
            self._error('empty value')
        result = self._sum(0)
        if self._peek() is not None:
            self._error(f'unexpected {self._peek()!r}')
        return result

    def _sum(self, depth):
        result = self._product(depth)
        while self._peek() in ('+', '-'):
            result = result + self._product(depth) if self._next() == '+' else \
                result - self._product(depth)
        return result

    def _product(self, depth):
        result = self._unary(depth)
        while self._peek() in ('*', '/'):
            op = self._next()
            right = self._unary(depth)
            if op == '*':
                result *= right
            elif right == 0:
                self._error('division by zero')
            else:
                result /= right
        return result

    def _unary(self, depth):
        if depth > MAX_DEPTH:
            self._error(f'nesting deeper than {MAX_DEPTH}')
        token = self._next()
        if token == '-':
            return -self._unary(depth + 1)
        if token == '+':
            return self._unary(depth + 1)
        if token == '(':
            result = self._sum(depth + 1)
            if self._next() != ')':
                self._error("missing ')'")
            return result
        if isinstance(token, float):
            return token
        self._error('missing number' if token is None else f'unexpected {token!r}')


def _split_values(body):
    """Split on the commas that are not inside parentheses."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(body):
        depth += (ch == '(') - (ch == ')')
        if ch == ',' and depth == 0:
            parts.append(body[start:i])
            start = i + 1
    parts.append(body[start:])
    return parts


def parse_spec(text, *, name='orientation', orthonormalize=False):
    """
    Parse orientation text into an :class:`Orientation` (kind, values, rotation).

    Parameters
    ----------
    text : str
        ``kind(v1, ...)`` (README, Orientation text), or the quoted ``kind: [v1, ...]`` form.
    name : str, keyword-only
        The input's name for error messages (``start``, ``goal``, ``waypoints[1]``).
    orthonormalize : bool, keyword-only
        Project a matrix with det > 0 onto SO(3) however far it is from a rotation.

    Raises
    ------
    OrientationError
        Any bad input, with a message naming the input, the rule and the value.

    """
    if not isinstance(text, str):
        fail(name, 'orientation must be text like kind(v1, ...)', repr(text))
    if len(text) > MAX_TEXT:
        fail(name, f'orientation text must be at most {MAX_TEXT} characters',
             f'got {len(text)}')
    match = _CALL.match(text) or _LIST.match(text)
    if not match:
        shown = text if len(text) <= 60 else text[:57] + '...'
        fail(name, 'orientation must be written kind(v1, v2, ...)', repr(shown))
    kind = parse_kind(match.group(1), name=name)
    body = match.group(2)
    parts = _split_values(body) if body.strip() else []
    values = np.array([_Expression(p, name).value() for p in parts], dtype=float)
    if values.size not in kind.counts:
        want = ' or '.join(str(c) for c in kind.counts)
        fail(name, f'{kind.name} takes {want} values', f'got {values.size}')
    if not np.all(np.isfinite(values)):
        fail(name, 'values must be finite numbers',
             np.array2string(values, separator=', ', max_line_width=ONE_LINE))
    position, moved = np.zeros(3), 0.0
    if kind.base == 'matrix':
        q, trans, moved_all = _matrices_to_quaternion(values[None], name, True, orthonormalize)
        quaternion, position, moved = q[0], trans[0], float(moved_all[0])
        if orthonormalize and moved > ORTHONORMAL_LIMIT:
            warn(f'{name}: matrix projected onto SO(3), moved by {moved:.4g} (Frobenius)',
                 stacklevel=2)
    else:
        quaternion = to_quaternion(kind, values, name=name)
    if kind.degrees:
        values = values * _degree_scale(kind)
    return Orientation(kind, values, quaternion, position, moved)


def _degree_scale(kind):
    scale = np.full(kind.counts[0], np.pi / 180)
    if kind.base == 'axis_angle':
        scale[:3] = 1.0
    return scale


def parse_orientation(text: str, *, name: str = 'orientation',
                      orthonormalize: bool = False) -> np.ndarray:
    """
    Parse orientation text into a unit quaternion (x, y, z, w).

    Parameters
    ----------
    text : str
        E.g. ``'euler_WUW(0, 2.3562, -pi/2)'`` or ``'rpy_deg(0, 0, 90)'``.
    name : str, keyword-only
        The input's name for error messages.
    orthonormalize : bool, keyword-only
        Project a non-orthonormal matrix (det > 0) onto SO(3) instead of refusing it.

    Returns
    -------
    ndarray, shape (4,)

    Examples
    --------
    >>> parse_orientation('rpy_deg(0, 0, 90)').round(6)
    array([0.      , 0.      , 0.707107, 0.707107])

    """
    return parse_spec(text, name=name, orthonormalize=orthonormalize).quaternion


def parse_pose(text: str, *, name: str = 'orientation',
               orthonormalize: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """
    Parse orientation text into (position (3,), quaternion (4,)).

    The position is the translation of a 4×4 ``matrix(...)``, zeros for every other kind.
    """
    spec = parse_spec(text, name=name, orthonormalize=orthonormalize)
    return spec.position, spec.quaternion


def format_orientation(q: npt.ArrayLike, kind: str = 'quaternion', *,
                       precision: int | None = None) -> str:
    """
    Format a unit quaternion (x, y, z, w) as orientation text of any kind.

    Parameters
    ----------
    q : array_like, shape (4,)
        A unit quaternion x, y, z, w.
    kind : str
        Any kind of the README's Orientation text (``euler_ZXZ``, ``rpy_deg``, ``axis_angle``,
        ...).
    precision : int, optional, keyword-only
        Digits after the point; by default full precision, so the text parses back to
        the same rotation.

    Examples
    --------
    >>> format_orientation([0, 0, 0, 1], 'rpy')
    'rpy(0, 0, 0)'

    """
    spec = parse_kind(kind)
    q = real_array(q, 'quaternion', 'format takes one (4,) quaternion of real numbers')
    if q.shape != (4,):
        raise OrientationError(f'quaternion: format takes one (4,) quaternion: got shape '
                               f'{q.shape}')
    values = from_quaternion(q, spec)
    if precision is not None and (isinstance(precision, bool) or not isinstance(
            precision, (int, np.integer)) or precision < 0):
        fail('precision', 'must be a whole number >= 0', brief(precision))
    return f'{spec.name}({", ".join(_number(v, precision) for v in values)})'


def _number(v, precision):
    v = float(v)
    if precision is not None:
        v = round(v, precision)
    if v == 0:
        return '0'
    if v == int(v) and abs(v) < 1e15:
        return str(int(v))
    return repr(v)
