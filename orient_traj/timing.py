"""Time-scaling profiles of the path parameter: s(t) and its first three derivatives on [0, T]."""
from dataclasses import dataclass
import math

import numpy as np

from orient_traj.errors import brief, fail

PROFILES = ('linear', 'cubic', 'quintic', 'trapezoidal', 'scurve')
# The profiles whose shape does not depend on the duration: s(t) = f(t/T).
SCALE_FREE = ('linear', 'cubic', 'quintic')
# scurve without max_jerk: each jerk phase lasts this share of its acceleration phase.
JERK_SHARE = 0.25
# The shortest acceleration phase, as a share of the duration: a limit that allows a shorter
# one (a path of almost no angle) gets this one, whose acceleration is lower still.
MIN_ACCEL_SHARE = 1e-12


def check_profile(profile):
    """Return ``profile`` if it is known, else raise OrientationError."""
    if not isinstance(profile, str) or profile not in PROFILES:
        fail('profile', 'must be one of ' + ', '.join(PROFILES), brief(profile))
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


@dataclass(frozen=True)
class Phases:
    """
    The phases of a ``trapezoidal`` or ``scurve`` profile of s from 0 to 1, in s.

    Attributes
    ----------
    duration : float
        T.
    ta : float
        Each of the acceleration and deceleration phases, 0 < t_a <= T/2 (the cruise is
        T - 2·t_a).
    tj : float
        Each jerk phase within them, 0 <= t_j <= t_a/2 (0: ``trapezoidal``; the phase of
        constant acceleration is t_a - 2·t_j).

    """

    duration: float
    ta: float
    tj: float = 0.0

    def scaled(self, duration):
        """Stretch the same shape to ``duration`` (rates scale by T/T′, T/T′², T/T′³)."""
        k = duration / self.duration
        return Phases(duration, self.ta * k, self.tj * k)

    def peaks(self):
        """Return the largest ds/dt, d²s/dt², |d³s/dt³| (inf for a jump of a trapezoid)."""
        v = 1 / (self.duration - self.ta)
        a = v / (self.ta - self.tj)
        return v, a, (a / self.tj if self.tj > 0 else math.inf)


def least_phases(profile, velocity=None, acceleration=None, jerk=None):
    """
    Find the least-time ``trapezoidal`` or ``scurve`` motion of s from 0 to 1, rest to rest.

    Parameters
    ----------
    profile : str
        ``trapezoidal`` (acceleration-limited; ``jerk`` unused) or ``scurve`` (jerk-limited;
        without ``jerk``, each jerk phase lasts ``JERK_SHARE`` of its acceleration phase).
    velocity, acceleration, jerk : float, optional
        Limits on ds/dt, d²s/dt², |d³s/dt³| (1/s, 1/s², 1/s³); None: unbounded.

    Returns
    -------
    Phases or None
        The time-optimal phases (Ruckig's rest-to-rest solution in one dimension), None if
        the limits set bound no finite acceleration (only ``velocity``, or none).

    """
    if profile == 'scurve' and jerk is not None:
        return _jerk_limited(velocity, acceleration, jerk)
    if acceleration is None:
        return None
    share = JERK_SHARE if profile == 'scurve' else 0.0
    # With jerk phases of a fixed share, the velocity gained is a·(1 − share)·t_a.
    gain = acceleration * (1 - share)
    ta = 1 / math.sqrt(gain)
    duration = 2 * ta
    if velocity is not None and gain * ta > velocity:
        ta = velocity / gain
        duration = ta + 1 / velocity
    return Phases(duration, ta, share * ta)


def _jerk_limited(v, a, j):
    """Time-optimal rest-to-rest s-curve over 1 (Biagiotti and Melchiorri, section 3.4)."""
    v = math.inf if v is None else v
    a = math.inf if a is None else a
    if math.isfinite(v):
        if v * j >= a * a:
            tj = a / j
            ta = tj + v / a
        else:
            tj = math.sqrt(v / j)
            ta = 2 * tj
        if 1 / v >= ta:
            # The cruise velocity is reached: T = t_a + 1/v.
            return Phases(ta + 1 / v, ta, tj)
    # No cruise: the acceleration limit is reached, or not.
    if math.isfinite(a) and 2 * a ** 3 <= j * j:
        tj = a / j
        ta = tj / 2 + math.sqrt(tj * tj / 4 + 1 / a)
    else:
        tj = (0.5 / j) ** (1 / 3)
        ta = 2 * tj
    return Phases(2 * ta, ta, tj)


def fill_phases(profile, duration, velocity=None, acceleration=None, jerk=None):
    """
    Find phases of ``profile`` over ``duration`` within the limits on s (None: none can).

    ``trapezoidal`` cruises at ``velocity`` for as long as it can (:func:`accel_time`);
    ``scurve`` with ``jerk`` is the time-optimal motion stretched to the duration (all its
    rates lower), without it as ``trapezoidal`` with jerk phases of ``JERK_SHARE``.
    """
    if profile == 'scurve' and jerk is not None:
        best = _jerk_limited(velocity, acceleration, jerk)
        if best.duration > duration * (1 + 1e-12):
            return None
        return best.scaled(duration)
    share = JERK_SHARE if profile == 'scurve' else 0.0
    gain = None if acceleration is None else acceleration * (1 - share)
    ta = accel_time(duration, velocity, gain)
    return None if ta is None else Phases(duration, ta, share * ta)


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
    if ta is None:
        ta = Phases(duration, duration / 3, JERK_SHARE * duration / 3 if profile == 'scurve'
                    else 0.0)
    elif not isinstance(ta, Phases):
        ta = Phases(duration, ta)
    return _phased(tau * duration, ta)


def _phased(t, phases):
    """Compute s and its derivatives of a trapezoid (t_j = 0) or a 7-phase s-curve, times ``t``."""
    duration, ta, tj = phases.duration, phases.ta, phases.tj
    v, a, _ = phases.peaks()
    # The deceleration mirrors the acceleration: s(t) = 1 − s(T − t). Without a cruise, the
    # sample at T/2 is the first of the deceleration, the phase that begins there (as a
    # sample on a join belongs to the segment that begins there).
    cruising = duration > 2 * ta * (1 + 1e-12)
    mirror = t > duration / 2 if cruising else t >= duration / 2
    r = np.where(mirror, duration - t, t)
    jerk = a / tj if tj > 0 else 0.0
    rise = r < tj
    hold = (r >= tj) & (r < ta - tj)
    fall = (r >= ta - tj) & (r < ta)
    cruise = r >= ta
    if not cruising:
        # No cruise: the sample at T/2 is in its phase (with the jerk of both its sides),
        # not in a cruise of no length.
        if tj > 0:
            fall |= cruise
        else:
            hold |= cruise
        cruise = np.zeros_like(cruise)
    rest = ta - r
    # Within the acceleration phase: jerk +J on [0, t_j], a on [t_j, t_a − t_j], −J after.
    s = np.select([rise, hold, fall],
                  [jerk * r ** 3 / 6, a * (r * r / 2 - tj * r / 2 + tj * tj / 6),
                   v * ta / 2 - v * rest + jerk * rest ** 3 / 6],
                  v * (r - ta / 2))
    ds = np.select([rise, hold, fall], [jerk * r * r / 2, a * (r - tj / 2),
                                        v - jerk * rest * rest / 2], v)
    dds = np.select([rise, hold, fall], [jerk * r, np.full_like(r, a), jerk * rest], 0.0)
    ddds = np.select([rise, fall], [np.full_like(r, jerk), np.full_like(r, -jerk)], 0.0)
    # The cruise is the same line from either end; the phases mirror.
    mirrored = mirror & ~cruise
    s = np.where(mirrored, 1 - s, np.where(cruise, v * (t - ta / 2), s))
    dds = np.where(mirror, -dds, dds)
    s[-1:] = np.where(t[-1:] >= duration, 1.0, s[-1:])
    return s, ds, dds, ddds
