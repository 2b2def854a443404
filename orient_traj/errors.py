"""The exceptions of orient_traj: one base class for every bad input, and how values are shown."""
import array
from typing import NoReturn
import warnings

import numpy as np

#: Longest part of a value from outside (a name, a text) that a message quotes.
SHOWN = 60
#: The line width numpy writes the numbers of a message within: one line, as it must be.
ONE_LINE = 10**6


class OrientationError(ValueError):
    """Bad input: the message names the input, the rule and the measured value."""


def fail(name: str, rule: str, value: str) -> NoReturn:
    """
    Raise an :class:`OrientationError` worded ``name: rule: value``.

    Parameters
    ----------
    name : str
        The input, as the user knows it (``goal``, ``waypoints[2]``, ``rate``).
    rule : str
        What the input must be.
    value : str
        What was measured or given.

    """
    raise OrientationError(f'{name}: {rule}: {value}')


def real_array(value: object, name: str, rule: str, rows: bool = False) -> np.ndarray:
    """
    Return `value` as a float ndarray, or refuse it in one line if it is not real numbers.

    numpy alone would raise its own error for text, turn None into nan, read bytes as
    their codes, use the hidden data of masked entries, and drop the imaginary part of
    complex numbers with only a warning (a rotation silently changed).

    Parameters
    ----------
    value : object
        Numbers, nested as the caller wants (its shape is the caller's to check).
    name : str
        The input, as the user knows it.
    rule : str
        What the input must be, for the message.
    rows : bool
        A refused 2-D `value` is named by its first bad row, ``name[i]``.

    Raises
    ------
    OrientationError
        ``name: rule: value`` for text, bytes, None, booleans, complex numbers, masked
        entries, a ragged nesting or anything that does not convert.

    """
    given, seen = _real(value)
    if given is not None:
        return given
    if rows and not isinstance(value, (str, bytes, bytearray, memoryview)):
        found = _bad_row(value, seen)
        if found is not None:
            fail(f'{name}[{found[0]}]', rule, brief(found[1]))
    fail(name, rule, brief(value))


# numpy >= 1.25 has it in numpy.exceptions, older ones at the top.
_COMPLEX_WARNING = getattr(getattr(np, 'exceptions', np), 'ComplexWarning')


def _real(value):
    """
    Convert `value` if it is real numbers (see `real_array`): (float ndarray or None, seen).

    ``seen`` is `value` as an ndarray, where numpy could make one (else None).
    """
    if isinstance(value, (str, bytes, bytearray, memoryview)) or (
            np.ma.isMaskedArray(value) and np.ma.getmaskarray(value).any()):
        return None, None
    try:
        given = np.asarray(value)
    except MemoryError:
        raise
    except Exception:  # noqa: B902 - whatever the value's own code raises, it is no number
        return None, None
    kind = given.dtype.kind
    if kind in 'iuf':
        return given.astype(float, copy=False), given
    if kind != 'O' or any(map(_not_number, given.flat)):
        return None, given
    try:
        # Objects: float() of each, which for a complex one only warns.
        with warnings.catch_warnings():
            warnings.simplefilter('error', _COMPLEX_WARNING)
            return given.astype(float), given
    except MemoryError:
        raise
    except Exception:  # noqa: B902 - whatever the value's own code raises, it is no number
        return None, given


def _not_number(item):
    return item is None or isinstance(item, _NOT_NUMBERS)


_NOT_NUMBERS = (str, bytes, bytearray, bool, np.bool_, complex, np.complexfloating)
_NOT_NUMBER = np.frompyfunc(_not_number, 1, 1)


def _bad_row(value, given):
    """
    Find the first row of a refused 2-D `value` that is not real numbers: (i, row), or None.

    `given` is `value` as an ndarray, if numpy could make one.
    """
    try:
        if given is not None and given.ndim == 2 and len(given):
            if given.dtype.kind == 'O':
                # Each item's type at once; a row that fails only to convert is found below.
                bad = _NOT_NUMBER(given).astype(bool).any(axis=1)
                if bad.any():
                    i = int(np.argmax(bad))
                    return i, given[i].tolist()
            elif given.dtype.kind == 'c':
                i = int(np.argmax((given.imag != 0).any(axis=1)))
                return i, given[i]
            else:
                return 0, given[0]
        for i, row in enumerate(value):
            if _real(row)[0] is None:
                return i, row
    except MemoryError:
        raise
    except Exception:  # noqa: B902 - a value that is not rows after all
        pass
    return None


def brief(value: object, limit: int = SHOWN) -> str:
    """
    Return `value` as :func:`shown` does, on one line, never costly or failing.

    A large array or list is described by its type and size rather than written out.
    """
    if isinstance(value, np.ndarray) and (value.ndim > 1 or value.size > 8):
        return f'{value.dtype} array of shape {value.shape}'
    if isinstance(value, (list, tuple)) and len(value) > 16:
        return f'a {type(value).__name__} of {len(value)} items'
    try:
        text = shown(value, limit)
    except Exception:  # noqa: B902 - a repr that fails or recurses too deep
        return f'a {type(value).__name__}'
    return ' '.join(text.split())


def limit_text(limit):
    """Write a tolerance as people write it: ``1e-3`` rather than ``0.001``."""
    mantissa, exponent = f'{limit:.0e}'.split('e')
    return f'{mantissa}e{int(exponent)}'


def shown(value: object, limit: int = SHOWN) -> str:
    """
    Return `value` as a one-line message quotes it: its repr, cut after `limit` characters.

    A cut value ends in ``…`` and its length, so that the line stays short whatever was sent.

    Parameters
    ----------
    value : object
        A str is cut before it is quoted; anything else is cut after.
    limit : int, optional
        How many characters of it to keep.

    Returns
    -------
    str
        The repr, or its first `limit` characters followed by ``… (N characters)``.

    """
    if isinstance(value, (array.array, tuple)):
        value = list(value)
    if isinstance(value, str):
        if len(value) <= limit:
            return repr(value)
        return f'{value[:limit]!r}… ({len(value)} characters)'
    return clip(repr(value), limit)


def clip(text: str, limit: int = SHOWN) -> str:
    """Return `text` cut after `limit` characters as :func:`shown` cuts it, without quotes."""
    return text if len(text) <= limit else f'{text[:limit]}… ({len(text)} characters)'


def printable(value: object) -> str:
    """
    Return `value` as text, its non-printable characters escaped as in a Python literal.

    Names from a file (topics, types, file names, metadata) go through it before they reach a
    terminal, so that a crafted file cannot send control sequences or forge a line.

    """
    text = str(value)
    if text.isprintable():
        return text
    return ''.join(char if char.isprintable() else repr(char)[1:-1] for char in text)
