"""The exceptions of orient_traj: one base class for every bad input, and how values are shown."""
import array
import contextlib
import contextvars
import reprlib
from typing import Iterator, NoReturn
import warnings

import numpy as np

#: Longest part of a value from outside (a name, a text) that a message quotes.
SHOWN = 60
#: The line width numpy writes the numbers of a message within: one line, as it must be.
ONE_LINE = 10**6


class OrientationError(ValueError):
    """Bad input: the message names the input, the rule and the measured value."""


_COLLECTED: 'contextvars.ContextVar[list[str] | None]' = contextvars.ContextVar(
    'orient_traj_collected_warnings', default=None)


def warn(message: str, stacklevel: int = 2) -> None:
    """
    Warn with a `UserWarning`; within `collected_warnings`, keep `message` for its caller.

    Parameters
    ----------
    message : str
        The warning, one line.
    stacklevel : int, optional
        As for `warnings.warn`, counted from the caller of `warn`.

    """
    kept = _COLLECTED.get()
    if kept is None:
        warnings.warn(message, UserWarning, stacklevel=stacklevel + 1)
    else:
        kept.append(message)


@contextlib.contextmanager
def collected_warnings() -> Iterator[list[str]]:
    """
    Collect the warnings of `warn` made in this thread (this context) instead of warning.

    Unlike `warnings.catch_warnings`, which swaps the process's filters, it neither sees
    another thread's warnings nor changes what they do.

    Yields
    ------
    list of str
        The messages, in the order they were made.

    """
    kept: list[str] = []
    token = _COLLECTED.set(kept)
    try:
        yield kept
    finally:
        _COLLECTED.reset(token)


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

    numpy alone would raise its own error for text, parse text of digits as numbers, turn
    None into nan, read a bytearray as its byte codes, use the hidden data of masked
    entries, and drop the imaginary part of complex numbers with only a warning (a rotation
    silently changed).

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
        ``name: rule: value`` for text, bytes, None, booleans, complex numbers, a masked
        array with masked entries, a ragged nesting, or anything that does not convert
        (with the reason it gave).

    """
    given, seen, error = _real(value)
    if given is not None:
        return given
    # The reason a value's own conversion gave (numpy's, for a ragged list, says less than
    # the list shown does).
    why = '' if error is None or isinstance(value, (list, tuple)) else ' (' + ' '.join(
        clip(f'{type(error).__name__}: {printable(error)}').split()) + ')'
    if rows:
        found = _bad_row(value, seen)
        if found is not None:
            fail(f'{name}[{found[0]}]', rule, brief(found[1]))
    fail(name, rule, brief(value) + why)


def _real(value):
    """
    Convert `value` if it is real numbers (see `real_array`): (floats, seen, error).

    ``floats`` is the float ndarray, or None if `value` is refused; ``seen`` is `value` as
    an ndarray where numpy could make one (else None); ``error`` is the exception its
    conversion raised, if any.
    """
    if isinstance(value, (str, bytes, bytearray)) or (
            np.ma.isMaskedArray(value) and np.ma.getmaskarray(value).any()):
        return None, None, None
    try:
        given = np.asarray(value)
    except MemoryError:
        raise
    except Exception as err:  # noqa: B902 - whatever the value's own code raises
        return None, None, err
    kind = given.dtype.kind
    if kind in 'iuf':
        return given.astype(float, copy=False), given, None
    try:
        # Objects: float() of each, once none is of a kind it would misread.
        if kind == 'O' and not any(map(_not_number, given.flat)):
            return given.astype(float), given, None
    except MemoryError:
        raise
    except Exception as err:  # noqa: B902 - whatever the value's own code raises
        return None, given, err
    return None, given, None


def _not_number(item):
    """Tell whether an object in an array is one float() would refuse or misread."""
    return item is None or isinstance(item, _NOT_NUMBERS) or (
        isinstance(item, np.ndarray) and item.dtype.kind not in 'iuf')


_NOT_NUMBERS = (str, bytes, bytearray, bool, np.bool_, complex, np.complexfloating)
_NOT_NUMBER = np.frompyfunc(_not_number, 1, 1)


def _bad_row(value, given):
    """
    Find the first row of a refused 2-D `value` that is not real numbers: (i, row), or None.

    `given` is `value` as an ndarray, if numpy could make one. None where `value` is not
    rows (a single orientation's values, say).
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
            elif isinstance(value, np.ndarray):
                return 0, given[0]  # text, bytes or booleans throughout
        elif given is not None and given.dtype.kind != 'O':
            return None
        # Mixed rows (numpy wrote them all as text), ragged ones, or objects.
        for i, row in enumerate(value):
            if isinstance(row, (str, bytes)) or not hasattr(row, '__len__'):
                return None
            if _real(row)[0] is None:
                return i, row
    except MemoryError:
        raise
    except Exception:  # noqa: B902 - a value that is not rows after all
        pass
    return None


_BRIEF = reprlib.Repr()
_BRIEF.maxlevel, _BRIEF.maxstring, _BRIEF.maxother, _BRIEF.maxlong = 3, SHOWN, SHOWN, SHOWN
_BRIEF.maxlist = _BRIEF.maxtuple = _BRIEF.maxdict = _BRIEF.maxset = 8


def brief(value: object, limit: int = SHOWN) -> str:
    """
    Return `value` as a message quotes it: one printable line, short, cheap to make.

    An array with more than a row or 8 values is described by its type and shape; lists,
    mappings and texts are written only up to their first items and characters.
    """
    try:
        if isinstance(value, np.ndarray) and (value.ndim > 1 or value.size > 8):
            return f'{value.dtype} array of shape {value.shape}'
        if isinstance(value, str):
            return ' '.join(printable(shown(value, limit)).split())
        text = _BRIEF.repr(value)
    except Exception:  # noqa: B902 - a repr that fails, or a number too long to write
        return f'a value of type {printable(type(value).__name__)}'
    return clip(' '.join(printable(text).split()), limit)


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


def clip_printable(value: object, limit: int = SHOWN) -> str:
    """
    Return `value` as :func:`printable` text cut after `limit` characters, as :func:`clip` cuts.

    It is cut before it is escaped, so that a long value costs no more than `limit` of it;
    a cut one ends in ``…`` and the length of `value` (before escaping).

    Parameters
    ----------
    value : object
        A name or value from a file (anything but a str is written with ``str``).
    limit : int, optional
        How many characters to keep.

    Returns
    -------
    str
        At most `limit` printable characters, then ``… (N characters)`` if it was cut.

    """
    text = str(value)
    escaped = printable(text[:limit])
    if len(text) <= limit and len(escaped) <= limit:
        return escaped
    return f'{escaped[:limit]}… ({len(text)} characters)'


#: Longest part of a path that a message quotes: its end, where the file's name is.
SHOWN_PATH = 160


def shown_path(path: object) -> str:
    """
    Return `path` as a message shows it: printable, and if long, its last `SHOWN_PATH`.

    A cut path starts with ``…`` and ends with its length.
    """
    text = printable(path)
    if len(text) <= SHOWN_PATH:
        return text
    return f'…{text[-SHOWN_PATH:]} ({len(text)} characters)'


def printable(value: object) -> str:
    """
    Return `value` as text, its non-printable characters escaped as in a Python literal.

    Names from a file (topics, types, file names, metadata) go through it before they reach a
    terminal, so that a crafted file cannot send control sequences or forge a line.

    """
    text = str(value)
    if text.isprintable():
        return text
    return text.translate(_ESCAPES)


class _Escapes(dict[int, str]):
    """
    What :meth:`str.translate` writes for each code point: itself, or its escape.

    Filled as characters are met, up to :data:`_MAX_ESCAPES` of them: the text is then
    escaped in one pass, in C, never a string object per character.
    """

    def __missing__(self, code: int) -> str:
        char = chr(code)
        escaped = char if char.isprintable() else repr(char)[1:-1]
        if len(self) < _MAX_ESCAPES:
            self[code] = escaped
        return escaped


# The code points whose escapes are kept (far more than any text from a robot holds).
_MAX_ESCAPES = 2 ** 16
_ESCAPES = _Escapes()
