"""The exceptions of orient_traj: one base class for every bad input."""
from typing import NoReturn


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


def limit_text(limit):
    """Write a tolerance as people write it: ``1e-3`` rather than ``0.001``."""
    mantissa, exponent = f'{limit:.0e}'.split('e')
    return f'{mantissa}e{int(exponent)}'
