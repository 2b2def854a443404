"""Time-scaling profiles of the path parameter: s(t) and its first three derivatives on [0, T]."""
import numpy as np

from orient_traj.errors import fail, shown

PROFILES = ('linear', 'cubic', 'quintic', 'trapezoidal')
# The shortest acceleration phase, as a share of the duration: a limit that allows a shorter
# one (a path of almost no angle) gets this one, whose acceleration is lower still.
MIN_ACCEL_SHARE = 1e-12


def check_profile(profile):
    """Return ``profile`` if it is known, else raise OrientationError."""
    if profile not in PROFILES:
        fail('profile', 'must be one of ' + ', '.join(PROFILES), shown(profile))
    return profile


def accel_time(duration, velocity=None, acceleration=None):
    """
    Find the acceleration phase of a trapezoidal profile of s from 0 to 1 over ``duration``.

    Parameters
    ----------
    duration : float
        T, in s.
    velocity, acceleration : float, optional
        Limits on ds/dt (1/s) and d²s/dt² (1/s²); without either the phases are T/3 each.

    Returns
    -------
    float
        t_a in (0, T/2].

    """
    if velocity is None and acceleration is None:
        return duration / 3
    if velocity is not None:
        if velocity * duration < 1:
            return None
        ta = max(min(duration - 1 / velocity, duration / 2), MIN_ACCEL_SHARE * duration)
        if acceleration is not None and 1 / ((duration - ta) * ta) > acceleration * (1 + 1e-9):
            return None
        return ta
    if acceleration * duration * duration < 4:
        return None
    # a·t_a·(T − t_a) = 1, the shorter acceleration phase, written without the cancellation
    # of (T − √(T² − 4/a))/2, which gives 0 for a large a.
    ta = 2 / (acceleration * (duration + np.sqrt(duration * duration - 4 / acceleration)))
    return float(min(max(ta, MIN_ACCEL_SHARE * duration), duration / 2))


def path_parameter(t, duration, profile='linear', ta=None):
    """
    s, ds/dt, d²s/dt² and d³s/dt³ at times ``t`` for a profile over ``duration``.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Times in [0, duration], s.
    duration : float
        T > 0, s.
    profile : str
        ``linear`` (constant rate), ``cubic`` (zero end velocity), ``quintic`` (zero end
        velocity and acceleration), ``trapezoidal`` (constant acceleration, cruise,
        constant deceleration).
    ta : float, optional
        The trapezoidal acceleration time (:func:`accel_time`).

    Returns
    -------
    s, ds, dds, ddds : ndarray, shape (N,)
        Each derivative is the one within [0, T] (one-sided at 0 and T); where d²s/dt²
        jumps (the phase switches of ``trapezoidal``), the one of the phase the sample is
        given to: a sample exactly at t_a or at T − t_a is in the cruise.

    """
    tau = np.clip(np.asarray(t, dtype=float) / duration, 0.0, 1.0)
    if profile == 'linear':
        return tau, np.full_like(tau, 1 / duration), np.zeros_like(tau), np.zeros_like(tau)
    if profile == 'cubic':
        return (tau * tau * (3 - 2 * tau), 6 * tau * (1 - tau) / duration,
                (6 - 12 * tau) / duration ** 2, np.full_like(tau, -12 / duration ** 3))
    if profile == 'quintic':
        return (tau ** 3 * (10 - 15 * tau + 6 * tau * tau),
                30 * tau * tau * (1 - tau) ** 2 / duration,
                60 * tau * (1 - tau) * (1 - 2 * tau) / duration ** 2,
                60 * (1 - 6 * tau + 6 * tau * tau) / duration ** 3)
    check_profile(profile)
    ta = duration / 3 if ta is None else ta
    v = 1 / (duration - ta)
    a = v / ta
    t = tau * duration
    rest = duration - t
    rising, falling = t < ta, rest < ta
    cruise = v * (t - ta / 2)
    s = np.where(rising, 0.5 * a * t * t, np.where(falling, 1 - 0.5 * a * rest * rest, cruise))
    ds = np.where(rising, a * t, np.where(falling, a * rest, v))
    dds = np.where(rising, a, np.where(falling, -a, 0.0))
    s[-1:] = np.where(tau[-1:] == 1, 1.0, s[-1:])
    return s, ds, dds, np.zeros_like(tau)
