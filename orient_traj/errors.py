"""The exceptions of orient_traj: one base class for every bad input, and how values are shown."""
import array
from typing import NoReturn

import numpy as np

#: Longest part of a value from outside (a name, a text) that a message quotes.
SHOWN = 60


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


def real_array(value: object, name: str, rule: str) -> np.ndarray:
    """
    Return `value` as a float ndarray, or refuse it in one line if it is not real numbers.

    numpy alone would raise its own error for text, turn None into nan, and drop the
    imaginary part of complex numbers with only a warning (a rotation silently changed).

    Parameters
    ----------
    value : object
        Numbers, nested as the caller wants (its shape is the caller's to check).
    name : str
        The input, as the user knows it.
    rule : str
        What the input must be, for the message.

    Raises
    ------
    OrientationError
        ``name: rule: value`` for text, None, complex numbers or a ragged nesting.

    """
    try:
        given = np.asarray(value)
        if given.dtype.kind == 'O':
            if any(item is None or isinstance(item, (str, bytes, complex))
                   for item in given.flat):
                raise TypeError
        elif given.dtype.kind not in 'biuf':
            raise TypeError
        return given.astype(float, copy=False)
    except (TypeError, ValueError, OverflowError):
        fail(name, rule, shown(value))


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
