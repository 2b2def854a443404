"""The representation kinds (README, Orientation text): names, value counts and conversions."""
import re
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from orient_traj.errors import fail, limit_text, ONE_LINE, real_array, shown
from orient_traj.rotations.axis_angle import (
    axis_angle_from_quaternion, quaternion_from_axis_angle, quaternion_from_rotation_vector,
    rotation_vector_from_quaternion)
from orient_traj.rotations.euler import euler_from_quaternion, quaternion_from_euler
from orient_traj.rotations.matrix import (
    check_matrix, matrix_from_quaternion, ORTHONORMAL_LIMIT, orthonormality_defect,
    project_to_rotation, quaternion_from_matrix)

QUATERNION_NORM_LIMIT = 1e-2
HOMOGENEOUS_LIMIT = 1e-6
MAX_ANGLE = 1e6
# Every kind, as written in text and accepted by the API (``_deg`` where angles are).
BASE_KINDS = ('quaternion', 'quaternion_wxyz', 'matrix', 'euler_<SEQ>', 'rpy', 'axis_angle',
              'rotation_vector')
SEQUENCES = tuple(a + b + c for a in 'xyz' for b in 'xyz' for c in 'xyz' if a != b != c)
SEQUENCES = SEQUENCES + tuple(s.upper() for s in SEQUENCES)
ALIASES = {'WUW': 'ZXZ', 'WVW': 'ZYZ', 'wuw': 'zxz', 'wvw': 'zyz'}
_COUNTS = {'quaternion': (4,), 'quaternion_wxyz': (4,), 'matrix': (9, 16), 'euler': (3,),
           'rpy': (3,), 'axis_angle': (4,), 'rotation_vector': (3,)}
_EULER = re.compile(r'^euler_([A-Za-z]{3})(_deg)?$', re.IGNORECASE)


class Kind(NamedTuple):
    """A parsed kind name."""

    base: str           # quaternion, quaternion_wxyz, matrix, euler, rpy, axis_angle, ...
    seq: str            # the Euler sequence (``xyz`` for rpy), else ''
    degrees: bool
    name: str           # canonical spelling, e.g. ``euler_ZXZ_deg``

    @property
    def counts(self):
        """Give the accepted numbers of values."""
        return _COUNTS[self.base]


def parse_kind(text, name='kind'):
    """
    Parse a kind name (``euler_WUW_deg``, ``RPY``, ``quaternion``) into a :class:`Kind`.

    Kind names are case-insensitive, Euler sequence letters are not.
    """
    if not isinstance(text, str):
        fail(name, 'kind must be a string', shown(text))
    euler = _EULER.match(text)
    if euler:
        seq = ALIASES.get(euler.group(1), euler.group(1))
        if seq not in SEQUENCES:
            fail(name, 'unknown Euler sequence (3 of xyz extrinsic or XYZ intrinsic, no two '
                 'adjacent alike, or WUW/WVW)', shown(euler.group(1)))
        degrees = bool(euler.group(2))
        return Kind('euler', seq, degrees, f'euler_{seq}' + ('_deg' if degrees else ''))
    low = text.lower()
    degrees = low.endswith('_deg')
    base = low[:-4] if degrees else low
    if base not in _COUNTS or base == 'euler':
        fail(name, 'unknown kind (one of ' + ', '.join(BASE_KINDS) + ', with _deg for angles)',
             shown(text))
    if degrees and base in ('quaternion', 'quaternion_wxyz', 'matrix'):
        fail(name, f'{base} has no angles, so no _deg form', shown(text))
    return Kind(base, 'xyz' if base == 'rpy' else '', degrees, low)


def _rows(values: npt.ArrayLike, kind: Kind, name: str) -> 'tuple[np.ndarray, bool]':
    array = real_array(values, name, 'values must be real numbers', rows=True)
    single = array.ndim == 1
    values = np.atleast_2d(array)
    if values.ndim != 2 or values.shape[-1] not in kind.counts:
        want = ' or '.join(str(c) for c in kind.counts)
        fail(name, f'{kind.name} takes {want} values', f'got shape {np.shape(values)}')
    bad = ~np.all(np.isfinite(values), axis=-1)
    if np.any(bad):
        i = int(np.argmax(bad))
        fail(_row_name(name, i, single), 'values must be finite numbers',
             np.array2string(values[i], separator=', ', max_line_width=ONE_LINE))
    return values, single


def _row_name(name, i, single):
    return name if single else f'{name}[{i}]'


def safe_norm(v):
    """Euclidean norms over the last axis that do not overflow on huge finite values."""
    v = np.asarray(v, dtype=float)
    top = np.max(np.abs(v), axis=-1)
    scale = np.where(top > 0, top, 1.0)
    with np.errstate(over='ignore'):
        return top * np.sqrt(np.sum((v / scale[..., None]) ** 2, axis=-1))


def _check_angles(angles, name, single):
    """Refuse angles (rad) so large that a float cannot tell rotations apart there."""
    bad = np.abs(angles) > MAX_ANGLE
    if np.any(bad):
        i = int(np.argmax(np.any(bad, axis=-1) if bad.ndim > 1 else bad))
        worst = float(np.max(np.abs(np.atleast_2d(angles)[i])))
        fail(_row_name(name, i, single), f'angles must be within ±{limit_text(MAX_ANGLE)} rad '
             '(floats cannot tell rotations apart beyond)', f'got {worst:.4g} rad')


def _check_quaternions(q, name, single):
    norm = safe_norm(q)
    bad = np.abs(norm - 1) > QUATERNION_NORM_LIMIT
    if np.any(bad):
        i = int(np.argmax(bad))
        if norm[i] == 0:
            fail(_row_name(name, i, single), 'quaternion must not be all zeros', '|q| = 0')
        fail(_row_name(name, i, single),
             f'quaternion must have unit norm (within {limit_text(QUATERNION_NORM_LIMIT)})',
             f'|q| = {norm[i]:.6g}')
    return q / norm[:, None]


def to_quaternion(kind: 'str | Kind', values: npt.ArrayLike, *, name: str = 'values',
                  orthonormalize: bool = False) -> np.ndarray:
    """
    Convert values of any kind to unit quaternions (x, y, z, w).

    Parameters
    ----------
    kind : str
        A kind name: ``quaternion``, ``quaternion_wxyz``, ``matrix``, ``euler_<SEQ>``,
        ``rpy``, ``axis_angle``, ``rotation_vector``, each angle kind also with ``_deg``.
    values : array_like, shape (k,) or (N, k)
        k values per rotation (9 or 16 for ``matrix``, row-major).
    name : str, keyword-only
        The input's name for error messages.
    orthonormalize : bool, keyword-only
        Project any matrix with det > 0 onto SO(3) instead of refusing it.

    Returns
    -------
    ndarray, shape (4,) or (N, 4)

    Raises
    ------
    OrientationError
        Bad kind, shape, non-finite values, non-unit quaternion, non-rotation matrix,
        4×4 with a bad last row, zero axis with a non-zero angle.

    Examples
    --------
    >>> to_quaternion('rpy_deg', [0, 0, 90]).round(6)
    array([0.      , 0.      , 0.707107, 0.707107])

    """
    spec = kind if isinstance(kind, Kind) else parse_kind(kind, name=name)
    rows, single = _rows(values, spec, name)
    scale = np.pi / 180 if spec.degrees else 1.0
    if spec.base == 'quaternion':
        q = _check_quaternions(rows, name, single)
    elif spec.base == 'quaternion_wxyz':
        q = _check_quaternions(rows[:, [1, 2, 3, 0]], name, single)
    elif spec.base == 'matrix':
        q = _matrices_to_quaternion(rows, name, single, orthonormalize)[0]
    elif spec.base in ('euler', 'rpy'):
        _check_angles(rows * scale, name, single)
        q = quaternion_from_euler(spec.seq, rows * scale)
    elif spec.base == 'axis_angle':
        axis_norm = safe_norm(rows[:, :3])
        bad = (axis_norm == 0) & (rows[:, 3] != 0)
        if np.any(bad):
            i = int(np.argmax(bad))
            fail(_row_name(name, i, single), 'axis_angle axis must be non-zero when the '
                 'angle is non-zero', f'axis (0, 0, 0), angle {rows[i, 3]:g}')
        _check_angles(rows[:, 3] * scale, name, single)
        # A unit axis first, so that huge finite axes do not overflow.
        unit = rows[:, :3] / np.where(axis_norm > 0, axis_norm, 1.0)[:, None]
        q = quaternion_from_axis_angle(np.column_stack([unit, rows[:, 3] * scale]))
    else:
        _check_angles(safe_norm(rows) * scale, name, single)
        q = quaternion_from_rotation_vector(rows * scale)
    return q[0] if single else q


def _matrices_to_quaternion(values, name, single, orthonormalize):
    """Quaternions and translations (zeros for 3×3) of checked 3×3 or 4×4 matrices."""
    n = values.shape[0]
    if values.shape[1] == 16:
        h = values.reshape(n, 4, 4)
        off = np.max(np.abs(h[:, 3] - [0, 0, 0, 1]), axis=-1)
        bad = off > HOMOGENEOUS_LIMIT
        if np.any(bad):
            i = int(np.argmax(bad))
            fail(_row_name(name, i, single),
                 f'4×4 matrix last row must be 0 0 0 1 (within {limit_text(HOMOGENEOUS_LIMIT)})',
                 np.array2string(h[i, 3], separator=' ', max_line_width=ONE_LINE))
        rot, trans = h[:, :3, :3], h[:, :3, 3]
    else:
        rot, trans = values.reshape(n, 3, 3), np.zeros((n, 3))
    det = np.linalg.det(rot)
    bad = det <= 0
    if not orthonormalize:
        bad |= orthonormality_defect(rot) > ORTHONORMAL_LIMIT
    if np.any(bad):
        i = int(np.argmax(bad))
        check_matrix(rot[i], _row_name(name, i, single), orthonormalize)  # raises, worded
    rotations, moved = project_to_rotation(rot)
    return quaternion_from_matrix(rotations), trans, moved


def from_quaternion(quats: npt.ArrayLike, kind: 'str | Kind') -> np.ndarray:
    """
    Values of any kind (README, Orientation text) from unit quaternions (x, y, z, w).

    Parameters
    ----------
    quats : array_like, shape (4,) or (N, 4)
        Unit quaternions x, y, z, w.
    kind : str
        As for :func:`to_quaternion`; ``matrix`` gives 9 values (3×3 row-major).

    Returns
    -------
    ndarray, shape (k,) or (N, k)
        In scipy's output ranges (README, Orientation text).

    Examples
    --------
    >>> from_quaternion([0, 0, 0.7071067811865476, 0.7071067811865476], 'rpy_deg').round(9)
    array([ 0.,  0., 90.])

    """
    spec = kind if isinstance(kind, Kind) else parse_kind(kind)
    q, single = _rows(quats, parse_kind('quaternion'), 'quaternion')
    q = _check_quaternions(q, 'quaternion', single)
    scale = 180 / np.pi if spec.degrees else 1.0
    if spec.base == 'quaternion':
        out = q
    elif spec.base == 'quaternion_wxyz':
        out = q[:, [3, 0, 1, 2]]
    elif spec.base == 'matrix':
        out = matrix_from_quaternion(q).reshape(-1, 9)
    elif spec.base in ('euler', 'rpy'):
        out = euler_from_quaternion(spec.seq, q) * scale
    elif spec.base == 'axis_angle':
        out = axis_angle_from_quaternion(q) * np.array([1, 1, 1, scale])
    else:
        out = rotation_vector_from_quaternion(q) * scale
    return out[0] if single else out
