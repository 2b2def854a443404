"""Planning: from start, waypoints and goal to a sampled :class:`Trajectory` with ω, α, j, V."""
from collections.abc import Mapping, Set as AbstractSet
from dataclasses import dataclass, field
import io
import json
import math
from typing import Any, Sequence

import numpy as np
import numpy.typing as npt

from orient_traj import interpolate, spline, summary
from orient_traj.errors import brief, fail, limit_text, real_array, shown
from orient_traj.jet import Jet
from orient_traj.rotations.euler import check_sequence, euler_from_quaternion
from orient_traj.rotations.kinds import parse_kind, to_quaternion
from orient_traj.text import format_orientation, Orientation, parse_spec
from orient_traj.timing import (
    check_profile, fill_phases, least_phases, path_parameter, SCALE_FREE)

METHODS = ('lin_euler', 'lin_matrix', 'lerp', 'slerp', 'squad', 'spline')
MAX_SAMPLES = 2_000_000
MAX_WAYPOINTS = 10_000
DEFAULT_SAMPLES = 100
# Durations and rates whose squares, reciprocals and products stay far from overflow: the
# profiles divide by T² (up to 1e12 /s² at 1 µs) and N = T·rate + 1 is counted exactly.
MIN_DURATION = 1e-6
MAX_DURATION = 1e6
MIN_RATE = 1e-6
MAX_RATE = 1e6
# The largest limit (rad/s, rad/s², rad/s³) and start rate, as the node's descriptors.
MAX_LIMIT = 1e9
# The limits by keyword: what they bound, the unit, the order of the time derivative.
LIMITS = (('max_velocity', 'rad/s', 1), ('max_acceleration', 'rad/s²', 2),
          ('max_jerk', 'rad/s³', 3))
# Relative tolerance of the limits.
LIMIT_TOLERANCE = 1e-6
# Samples of the dense evaluation that finds a path's peak rates for the least time.
DENSE_SAMPLES = 4097
# The share of each limit the search for a moving start's least time keeps clear of.
SEARCH_MARGIN = 1e-4
# The search for a moving start's least time: its rough rounds (spans over a guess: shorter
# than it, about it, longer; the spans about it first), their samples a segment and whether
# the peaks between samples are found closely; the largest peak/limit of a dip between rough
# spans that closer ones look into; then its close rounds (spans over an estimate) and their
# samples a segment.
ROUGH_SPANS = tuple(np.geomspace(low, high, count) for low, high, count in (
    (5e-4, 0.5, 16), (0.5, 2.5, 10), (2.5, 2.5e3, 40)))
ROUGH_SAMPLES = 24
ROUGH_BETWEEN = False
ROUGH_DIP = 1.25
CLOSE_SPANS = np.geomspace(1 / 1.03, 1.03, 8)
CLOSE_SAMPLES = 64
# A turn θ at rest at both ends over T by the quintic 10τ³ − 15τ⁴ + 6τ⁵ peaks at 15/8·θ/T,
# 10/√3·θ/T² and 60·θ/T³.
QUINTIC_PEAKS = (15 / 8, 10 / math.sqrt(3), 60.0)
# A path that turns less than this (rad) does not move: its least time is one period.
NO_TURN = 1e-12
CSV_COLUMNS = ('t', 'qx', 'qy', 'qz', 'qw', 'wx', 'wy', 'wz', 'speed')
# The kind of a key given as a quaternion array (parsed once).
_QUATERNION = parse_kind('quaternion')


@dataclass(eq=False)
class Trajectory:
    """
    A sampled orientation trajectory (arrays in SI units, quaternions x, y, z, w).

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample times, s, from 0 to ``duration``.
    quaternions : ndarray, shape (N, 4)
        Unit, sign-continuous; the first is the start, the last the goal.
    angular_velocity, angular_acceleration, angular_jerk : ndarray, shape (N, 3)
        ω (rad/s), α = dω/dt (rad/s²) and j = dα/dt (rad/s³) in the parent frame, from the
        method's analytic derivatives. Where α jumps by design (the phase switches of
        ``trapezoidal``, the joins of segments; the start and stop from and to rest, outside
        [0, T], of ``linear`` (a jump of ω) and ``cubic``), a sample's j is the one-sided
        derivative on the side its α belongs to: the phase a switch sample is given to
        (the cruise, :func:`~orient_traj.timing.path_parameter`), the segment that begins
        at a waypoint, the motion itself at the first and last samples. Never infinite.
    speed : ndarray, shape (N,)
        The paper's V: mean chordal distance of each sample to its neighbours.
    positions : ndarray, shape (N, 3)
        Linear between the keys' positions (translations of 4×4 matrices, else zero).
    keys : ndarray, shape (K, 4)
        Start, waypoints and goal as interpolated (after the shortest-path choice).
    matrix_defect, matrix_det : ndarray, shape (N,) or None
        ``lin_matrix`` only: ‖MᵀM − I‖ and det(M) of the raw interpolated matrix.
    metrics : dict
        ``path_angle`` (rad travelled), ``direct_angle`` (start to goal, rad),
        ``max_angular_velocity``, ``max_angular_acceleration``, ``max_angular_jerk`` (the
        largest ‖ω‖, ‖α‖, ‖j‖ over the samples), ``speed_spread``
        (max/min of V over interior samples), ``orthonormality_defect`` (max of
        ``matrix_defect``; 0 for the other methods).

    """

    t: np.ndarray
    quaternions: np.ndarray
    angular_velocity: np.ndarray
    angular_acceleration: np.ndarray
    angular_jerk: np.ndarray
    speed: np.ndarray
    positions: np.ndarray
    keys: np.ndarray
    method: str
    profile: str
    duration: float
    rate: float | None = None
    euler_seq: str | None = None
    matrix_defect: np.ndarray | None = None
    matrix_det: np.ndarray | None = None
    metrics: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        """Count the samples."""
        return len(self.t)

    def to_array(self) -> np.ndarray:
        """Return the csv columns ``t,qx,qy,qz,qw,wx,wy,wz,speed`` as an (N, 9) array."""
        return np.column_stack([self.t, self.quaternions, self.angular_velocity, self.speed])

    def to_csv(self) -> str:
        """Format the trajectory as csv text, columns ``t,qx,qy,qz,qw,wx,wy,wz,speed``."""
        buf = io.StringIO()
        np.savetxt(buf, self.to_array(), fmt='%.17g', delimiter=',',
                   header=','.join(CSV_COLUMNS), comments='')
        return buf.getvalue()

    def to_dict(self) -> dict[str, Any]:
        """
        Return the trajectory as plain lists and numbers (for JSON).

        A number that is not finite (``speed_spread`` of a path that stops on the way is
        infinite) is None, so that the dict is strict JSON.
        """
        return {
            'method': self.method, 'profile': self.profile, 'duration': _finite(self.duration),
            'rate': _finite(self.rate), 'samples': len(self), 'euler_seq': self.euler_seq,
            'keys': [format_orientation(k) for k in self.keys],
            'metrics': {name: _finite(value) for name, value in self.metrics.items()},
            't': _list(self.t), 'quaternions': _list(self.quaternions),
            'angular_velocity': _list(self.angular_velocity),
            'angular_acceleration': _list(self.angular_acceleration),
            'angular_jerk': _list(self.angular_jerk),
            'speed': _list(self.speed), 'positions': _list(self.positions),
        }

    def to_json(self) -> str:
        """Format the trajectory as strict JSON text (:meth:`to_dict`: null, never NaN)."""
        return json.dumps(self.to_dict(), allow_nan=False)


def _finite(value):
    """Return ``value``, or None if it is a number that is not finite."""
    if isinstance(value, (float, np.floating)) and not np.isfinite(value):
        return None
    return value


def _list(array):
    """Return ``array`` as nested lists, None where a value is not finite."""
    if np.isfinite(array).all():
        return array.tolist()
    values = array.astype(object)
    values[~np.isfinite(array)] = None
    return values.tolist()


def check_method(method):
    """Return ``method`` if it is known, else raise OrientationError."""
    if not isinstance(method, str) or method not in METHODS:
        fail('method', 'must be one of ' + ', '.join(METHODS), brief(method))
    return method


def _positive(name, value, low=0.0, high=None, unit=''):
    """Return ``value`` as a float if it is a finite number > 0 within [low, high]."""
    number = math.nan
    if not isinstance(value, bool) and isinstance(value, (int, float, np.floating, np.integer)):
        try:
            number = float(value)
        except OverflowError:
            pass  # an int beyond any float
    if not (math.isfinite(number) and number > 0):
        fail(name, 'must be a finite number > 0', brief(value))
    if number < low or (high is not None and number > high):
        bounds = (f'from {limit_text(low)} to {limit_text(high)}' if low else
                  f'at most {limit_text(high)}')
        fail(name, f'must be {bounds} {unit}'.rstrip(), repr(number))
    return number


def _duration(value):
    return _positive('duration', value, MIN_DURATION, MAX_DURATION, 's')


def sample_times(samples=None, duration=None, rate=None):
    """
    Resolve the samples/duration/rate rules (README, Python API) into sample times.

    Returns
    -------
    t : ndarray, shape (N,)
    duration : float
        The span the path is planned over (the last sample's time).
    rate : float or None

    """
    if samples is not None:
        if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)):
            if not (isinstance(samples, float) and samples.is_integer()):
                fail('samples', 'must be a whole number >= 2', repr(samples))
        n = int(samples)
        if n < 2 or n > MAX_SAMPLES:
            fail('samples', f'must be a whole number from 2 to {MAX_SAMPLES}', repr(samples))
    if rate is not None:
        rate = _positive('rate', rate, MIN_RATE, MAX_RATE, 'Hz')
        if duration is None and samples is not None:
            fail('samples', 'give samples with duration, or duration with rate, not samples '
                 'with rate', f'samples={samples!r}, rate={rate!r}')
        duration = _duration(1.0 if duration is None else duration)
        count = round(duration * rate) + 1
        if count > MAX_SAMPLES:
            fail('duration', f'duration·rate + 1 must be at most {MAX_SAMPLES} samples',
                 f'{duration!r} s × {rate!r} Hz = {count} samples')
        if count < 2:
            fail('duration', 'duration·rate must give at least 2 samples',
                 f'{duration!r} s × {rate!r} Hz')
        if samples is not None and int(samples) != count:
            fail('samples', 'must equal round(duration·rate) + 1 when all three are given',
                 f'samples={samples!r}, duration·rate + 1 = {count}')
        t = np.arange(count) / rate
        return t, float(t[-1]), rate
    duration = _duration(1.0 if duration is None else duration)
    n = DEFAULT_SAMPLES if samples is None else int(samples)
    return np.linspace(0.0, duration, n), duration, None


def _key(value, name, orthonormalize):
    if isinstance(value, Orientation):
        return value
    if isinstance(value, str):
        return parse_spec(value, name=name, orthonormalize=orthonormalize)
    rule = 'orientation must be text or one (4,) quaternion x, y, z, w'
    values = real_array(value, name, rule)
    if values.shape != (4,):
        fail(name, rule, shown(value) if values.ndim == 0 else f'shape {values.shape}')
    q = to_quaternion(_QUATERNION, values, name=name)
    return Orientation(_QUATERNION, q, q, np.zeros(3), 0.0)


def parse_keys(start, goal, waypoints=(), orthonormalize=False):
    """Parse start, waypoints and goal into :class:`~orient_traj.text.Orientation` keys."""
    # A set has no order of its own (its waypoints would come in any), and a mapping's
    # items are not orientations.
    listed = hasattr(waypoints, '__len__') and not isinstance(
        waypoints, (str, bytes, bytearray, Mapping, AbstractSet))
    if not listed or (isinstance(waypoints, np.ndarray) and waypoints.ndim == 0):
        fail('waypoints', 'must be a list of orientations', brief(waypoints))
    if len(waypoints) > MAX_WAYPOINTS:
        fail('waypoints', f'at most {MAX_WAYPOINTS} waypoints', f'got {len(waypoints)}')
    keys = [_key(start, 'start', orthonormalize)]
    rows = _quaternion_rows(waypoints)
    if rows is None:
        keys += [_key(w, f'waypoints[{i}]', orthonormalize) for i, w in enumerate(waypoints)]
    else:
        # Checked and normalised at once, with the same messages as one by one.
        keys += [Orientation(_QUATERNION, q, q, np.zeros(3), 0.0)
                 for q in to_quaternion(_QUATERNION, rows, name='waypoints')]
    keys.append(_key(goal, 'goal', orthonormalize))
    return keys


def _quaternion_rows(waypoints):
    """Waypoints that are float quaternions already, as one (K, 4) array; else None."""
    if type(waypoints) is np.ndarray:
        if waypoints.dtype == np.float64 and waypoints.ndim == 2 and waypoints.shape[1] == 4:
            return waypoints
        return None
    if len(waypoints) > 1 and all(type(w) is np.ndarray and w.dtype == np.float64
                                  and w.shape == (4,) for w in waypoints):
        return np.stack(waypoints)
    return None


def _euler_sequence(keys, euler_seq):
    if euler_seq:
        if euler_seq.lower() == 'rpy':
            return 'xyz'
        return check_sequence(parse_kind(f'euler_{euler_seq}', name='euler_seq').seq,
                              'euler_seq')
    for key in (keys[0], keys[-1]):
        if key.kind.base in ('euler', 'rpy'):
            return key.kind.seq
    return 'xyz'


def _euler_keys(keys, seq):
    """Each key's angles in ``seq``: as written where it was written so, else extracted."""
    return np.array([k.values if k.kind.base in ('euler', 'rpy') and k.kind.seq == seq
                     else euler_from_quaternion(seq, k.quaternion) for k in keys])


def plan(start: str | npt.ArrayLike, goal: str | npt.ArrayLike, *,
         waypoints: Sequence[str | npt.ArrayLike] = (), method: str = 'slerp',
         profile: str = 'linear', samples: int | None = None, duration: float | None = None,
         rate: float | None = None, euler_seq: str | None = None, orthonormalize: bool = False,
         max_velocity: float | None = None, max_acceleration: float | None = None,
         max_jerk: float | None = None, initial_velocity: npt.ArrayLike | None = None,
         initial_acceleration: npt.ArrayLike | None = None,
         max_duration: float = MAX_DURATION, max_samples: int = MAX_SAMPLES) -> Trajectory:
    """
    Plan an orientation trajectory from ``start`` through ``waypoints`` to ``goal``.

    Parameters
    ----------
    start, goal : str or array_like, shape (4,)
        Orientation text (README, Orientation text) or a unit quaternion x, y, z, w.
    waypoints : sequence of str or array_like, keyword-only
        Orientations in between; every segment gets the same share of the path (``spline``:
        a share of the time in proportion to its turn angle).
    method : str, keyword-only
        ``lin_euler``, ``lin_matrix``, ``lerp``, ``slerp`` (default), ``squad`` or
        ``spline``.
    profile : str, keyword-only
        ``linear`` (default), ``cubic``, ``quintic``, ``trapezoidal`` or ``scurve``.
    samples : int, optional, keyword-only
        Alone: N samples over 1 s; with ``duration``: N samples over [0, duration].
    duration : float, optional, keyword-only
        s, from ``MIN_DURATION`` (1e-6) to ``MAX_DURATION`` (1e6). With ``rate``:
        N = round(duration·rate) + 1 samples at t_i = i/rate. None with ``rate`` and a
        limit: the least duration that keeps every limit set (README, Motion).
    rate : float, optional, keyword-only
        Hz, from ``MIN_RATE`` (1e-6) to ``MAX_RATE`` (1e6).
    euler_seq : str, optional, keyword-only
        The sequence of ``lin_euler`` (default: the one start or goal was written in,
        else ``xyz`` = rpy).
    orthonormalize : bool, keyword-only
        Project non-orthonormal matrices (det > 0) onto SO(3) instead of refusing them.
    max_velocity, max_acceleration, max_jerk : float, optional, keyword-only
        Limits on ‖ω‖ (rad/s), ‖α‖ (rad/s²) and ‖j‖ (rad/s³) at every sample, > 0 and at
        most ``MAX_LIMIT`` (1e9), for every method and profile. ``trapezoidal`` and
        ``scurve`` are shaped by them; a plan that exceeds one is refused.
    initial_velocity, initial_acceleration : array_like, shape (3,), optional, keyword-only
        ω (rad/s) and α (rad/s²) of the first sample, parent frame (default rest). Only
        ``spline`` starts moving, timed as a whole (profile ``linear``).
    max_duration : float, keyword-only
        s: the longest least time accepted (at most ``MAX_DURATION``); found before any
        sample is made.
    max_samples : int, keyword-only
        The most samples accepted (at most ``MAX_SAMPLES``), checked before the samples are
        made.

    Returns
    -------
    Trajectory

    Raises
    ------
    OrientationError
        Any bad input, named (``start``, ``goal``, ``waypoints[2]``, ``rate``, ...).

    Examples
    --------
    >>> traj = plan('euler_WUW(0, 0, 0)', 'euler_WUW(0, 2.3562, -pi/2)', samples=50)
    >>> traj.quaternions.shape, round(traj.metrics['speed_spread'], 9)
    ((50, 4), 1.0)

    """
    check_method(method)
    check_profile(profile)
    if not (orthonormalize is None or isinstance(orthonormalize, (bool, np.bool_)) or
            (isinstance(orthonormalize, int) and orthonormalize in (0, 1))):
        fail('orthonormalize', 'must be True or False', brief(orthonormalize))
    orthonormalize = bool(orthonormalize)
    if euler_seq is not None and not isinstance(euler_seq, str):
        fail('euler_seq', 'must be a sequence name such as ZXZ or xyz', brief(euler_seq))
    if euler_seq:
        # Checked whatever the method, so that a mistyped sequence is never silently unused.
        _euler_sequence((), euler_seq)
    limits = {name: None if value is None else _positive(name, value, high=MAX_LIMIT, unit=unit)
              for (name, unit, _), value in zip(LIMITS, (max_velocity, max_acceleration,
                                                         max_jerk))}
    state = _start_state(method, profile, limits, initial_velocity, initial_acceleration)
    least = asks_least_time(duration, rate, limits)
    if least:
        # Checked first, so that a bad rate is named as such (not as a duration).
        _positive('rate', rate, MIN_RATE, MAX_RATE, 'Hz')
        if samples is not None:
            fail('samples', 'give samples with duration, or duration with rate, not samples '
                 'with rate', f'samples={samples!r}, rate={rate!r}')
    keys = parse_keys(start, goal, waypoints, orthonormalize)
    quats = interpolate.shortest_path(np.array([k.quaternion for k in keys]))
    kept = _distinct(quats) if method == 'spline' else np.arange(len(quats))
    quats = quats[kept]
    seq = _euler_sequence(keys, euler_seq) if method == 'lin_euler' else None
    path = _Path(method, profile, quats, keys, seq, limits, state)

    max_duration = min(max_duration, MAX_DURATION)
    max_samples = min(max_samples, MAX_SAMPLES)
    if least:
        bound = path.least_bound()
        if bound > max_duration:
            _too_long(f'at least {bound:.3g} s with {_set_limits(limits)}', max_duration)
        span, phases = path.least_time(rate)
        if span > max_duration or span * rate >= max_samples:
            _too_long(f'{span:.6g} s at {rate:g} Hz (raise the limits or lower the rate)',
                      max_duration, f' and {max_samples} samples')
        t, span, rate = sample_times(None, span, rate)
    else:
        t, span, rate = sample_times(samples, duration, rate)
        if len(t) > max_samples:
            fail('duration', f'duration·rate + 1 must be at most {max_samples} samples',
                 f'{span:g} s × {rate:g} Hz = {len(t)} samples')
        phases = path.phases(span)
    for _ in range(8):
        q, omega, alpha, jerk, defect, det, seg, local = path.sample(t, span, phases)
        peaks = path.peaks(omega, alpha, jerk)
        if not least:
            break
        # The dense search can miss a peak between its samples by a hair: stretch until
        # the samples themselves keep the limits (each pass scales every rate down).
        stretch = path.overshoot(peaks)
        if stretch <= 1:
            break
        t, span, rate = sample_times(None, _on_grid(span * stretch * (1 + 1e-9), rate), rate)
        phases = None if phases is None else phases.scaled(span)
    q /= summary.norms(q)[:, None]
    key_positions = np.array([keys[i].position for i in kept])
    if (key_positions == key_positions[0]).all():
        # Keys without translations (every kind but a 4×4 matrix): one point throughout.
        positions = np.repeat(key_positions[:1], len(t), axis=0)
    else:
        positions = summary.positions(key_positions, seg, local)
    speed, metrics = summary.summarize(quats, q, omega, alpha, jerk, defect, peaks)
    for name, unit, _ in LIMITS:
        key = name.replace('max_', 'max_angular_')
        _check_limit(name, limits[name], metrics[key], unit, method, profile, least)
    return Trajectory(t=t, quaternions=q, angular_velocity=omega, angular_acceleration=alpha,
                      angular_jerk=jerk, speed=speed, positions=positions, keys=quats,
                      method=method, profile=profile, duration=span, rate=rate, euler_seq=seq,
                      matrix_defect=defect, matrix_det=det, metrics=metrics)


def asks_least_time(duration, rate, limits):
    """
    Tell whether plan keywords ask for the least time: no duration, a rate, a limit.

    ``limits`` maps the names of ``LIMITS`` (any of them) to their values or None.
    """
    return duration is None and rate is not None and any(
        limits.get(name) is not None for name, _, _ in LIMITS)


def _vector(name, value):
    """Return ``value`` as a finite (3,) float array, else raise OrientationError."""
    array = real_array(value, name, 'must be three numbers x, y, z')
    if array.shape != (3,):
        fail(name, 'must be three numbers x, y, z', f'shape {array.shape}')
    if not np.isfinite(array).all() or np.abs(array).max() > MAX_LIMIT:
        fail(name, f'must be finite numbers of at most {limit_text(MAX_LIMIT)} each',
             shown(value))
    return array


def _start_state(method, profile, limits, velocity, acceleration):
    """Check the start state; return (ω, α) if the plan starts moving, else None."""
    state = []
    for name, value, limit in (('initial_velocity', velocity, 'max_velocity'),
                               ('initial_acceleration', acceleration, 'max_acceleration')):
        vector = np.zeros(3) if value is None else _vector(name, value)
        norm = float(np.linalg.norm(vector))
        bound = limits[limit]
        if bound is not None and norm > bound * (1 + LIMIT_TOLERANCE):
            fail(name, f'must be within {limit}={bound:g}', f'|{name}| = {norm:.6g}')
        state.append(vector)
    if not (state[0].any() or state[1].any()):
        return None
    name = 'initial_velocity' if state[0].any() else 'initial_acceleration'
    if method != 'spline':
        fail(name, 'only method spline starts moving', f'method {method}')
    if profile != 'linear':
        fail('profile', 'a moving start is timed as a whole: use profile linear',
             shown(profile))
    return state[0], state[1]


def _distinct(quats):
    """
    Index the keys a spline goes through: none that repeats the one kept before it.

    A segment of no turn would take no time; the goal is always kept (in place of a key
    it repeats), the start too.
    """
    if len(quats) == 2:
        return np.arange(2)
    kept = [0]
    for i in range(1, len(quats)):
        if summary.segment_angles(quats[[kept[-1], i]])[0] > NO_TURN:
            kept.append(i)
        elif i == len(quats) - 1:
            if len(kept) > 1:
                kept[-1] = i
            else:
                kept.append(i)
    return np.array(kept)


def _set_limits(limits):
    """Write the limits that are set as ``name=value`` text."""
    return ', '.join(f'{name}={value:g}' for name, value in limits.items() if value is not None)


def _too_long(value, most=MAX_DURATION, also=''):
    """Refuse a least time beyond `most` s (and ``also``), shown as ``value``."""
    written = f'{most:g}'
    fail('duration', 'the least time must be at most '
         f'{limit_text(most) if "e" in written else written} s{also}', value)


def _on_grid(span, rate):
    """Round ``span`` up to a whole number of sample periods at ``rate``."""
    return max(1, math.ceil(span * rate * (1 - 1e-12))) / rate


class _Path:
    """One plan's keys and method, sampled at any times, timed by its profile and limits."""

    def __init__(self, method, profile, quats, keys, seq, limits, state):
        self.method, self.profile, self.quats, self.limits = method, profile, quats, limits
        self.state = state
        self.angles = _euler_keys(keys, seq) if method == 'lin_euler' else None
        self.seq = seq
        self.segments = len(quats) - 1
        self.spline = None
        self._prepared = None
        self._divisors = None
        if method == 'spline' and state is not None:
            # Every use of a moving start's path needs its chart, which has the turns.
            self.reach = float(self._chart().angles.sum())
        else:
            turns = summary.segment_angles(quats)
            # An upper bound of |ω|/ṡ for a piecewise slerp (each segment turns its angle in
            # its share of s), the scale of the profile's limits on s; the sampled peaks judge.
            self.reach = float(turns.sum()) if method == 'spline' else \
                self.segments * float(turns.max())
            if method == 'spline':
                self.spline = spline.Spline(quats, 1.0)

    def scaled_limits(self):
        """
        Scale the limits to s's derivatives: each rate limit over the path's reach.

        Never 0 (a limit of 5e-324 over a turn of π underflows), so that every time the
        profiles derive from them is finite or refused as too long.
        """
        return [None if self.limits[name] is None or self.reach <= NO_TURN else
                max(self.limits[name] / self.reach, 1e-300) for name, _, _ in LIMITS]

    def phases(self, span):
        """Find the phases of a trapezoidal or scurve profile over ``span``, within the limits."""
        if self.profile in SCALE_FREE or self.state is not None:
            return None
        phases = fill_phases(self.profile, span, *self.scaled_limits())
        if phases is None:
            # Name the limit that binds: the one whose least time, alone, is the longest.
            alone: dict[str, float] = {}
            for k, ((name, _, _), scaled) in enumerate(zip(LIMITS, self.scaled_limits())):
                if scaled is None:
                    continue
                if k == 0:
                    # A cruise at the limit all the way: 1/v, the least a velocity allows.
                    alone[name] = 1 / scaled
                else:
                    one: list[float | None] = [None, None, None]
                    one[k] = scaled
                    best = least_phases(self.profile, *one)
                    alone[name] = best.duration if best is not None else 0.0
            name = max(alone, key=lambda n: alone[n])
            units = {n: u for n, u, _ in LIMITS}
            if alone[name] > span:
                why = f'{name}={self.limits[name]:g} {units[name]} alone needs ' \
                    f'{alone[name]:.4g} s'
            else:
                why = ' and '.join(f'{n}={self.limits[n]:g} {units[n]}' for n in alone) + \
                    ' together need longer'
            fail(name, 'limits too low to turn the path in the duration',
                 f'{self.reach:.4g} rad in {span:.4g} s: {why} (lengthen the duration, or '
                 'ask for the least time)')
        return phases

    def sample(self, t, span, phases):
        """Sample the path at times ``t`` of a plan over ``span``."""
        if self.state is not None:
            # Timed as a whole: the spline's own time is real time.
            return _on_spline(spline.Spline(self.quats, span, prepared=self._chart()), t)
        s, ds, dds, ddds = path_parameter(t, span, self.profile, phases)
        if self.spline is not None:
            return _on_spline(self.spline, s, ds, dds, ddds)
        seg, local = interpolate.segments(self.segments, s)
        n = self.segments
        h = Jet(local, ds * n, dds * n, ddds * n)
        defect = det = None
        if self.method == 'lin_matrix':
            q, omega, alpha, jerk, defect, det = interpolate.lin_matrix(self.quats, seg, h)
        elif self.method == 'slerp':
            q, omega, alpha, jerk = interpolate.slerp_kinematics(self.quats, seg, h)
        elif self.method == 'squad':
            q, omega, alpha, jerk = interpolate.squad_kinematics(self.quats, seg, h)
        else:
            if self.method == 'lin_euler':
                qj = interpolate.lin_euler(self.angles, self.seq, seg, h)
            else:
                qj = getattr(interpolate, self.method)(self.quats, seg, h)
            q, omega, alpha, jerk = interpolate.kinematics(qj)
        return q, omega, alpha, jerk, defect, det, seg, local

    def peaks(self, omega, alpha, jerk):
        """Find the largest ‖ω‖, ‖α‖, ‖j‖ of samples."""
        return [summary.peak_norm(x) for x in (omega, alpha, jerk)]

    def overshoot(self, peaks):
        """Find the stretch of time that brings every peak within its limit (1: none needed)."""
        stretch = 1.0
        for (name, _, order), peak in zip(LIMITS, peaks):
            limit = self.limits[name]
            if limit is not None and peak > limit * (1 + LIMIT_TOLERANCE / 2):
                stretch = max(stretch, (peak / limit) ** (1 / order))
        return stretch

    def least_bound(self):
        """
        Return a duration no plan of this turn can beat within the limits, s.

        The direct angle θ takes at least θ/v; from rest to rest at least 2·√(θ/a) and
        (32·θ/j)^(1/3) (the one-dimensional optima with one limit each).
        """
        # One segment's reach is its angle.
        theta = self.reach if self.segments == 1 else \
            float(summary.segment_angles(self.quats[[0, -1]])[0])
        bounds = [0.0]
        v, a, j = (self.limits[name] for name, _, _ in LIMITS)
        with np.errstate(over='ignore'):
            if v is not None:
                bounds.append(theta / v)
            if self.state is None and a is not None:
                bounds.append(2 * math.sqrt(theta / a))
            if self.state is None and j is not None:
                bounds.append((32 * theta / j) ** (1 / 3))
        return max(bounds)

    def least_time(self, rate):
        """Find the least duration on the grid of ``rate`` within the limits, and its phases."""
        if self.state is not None:
            return _on_grid(self._moving_least(), rate), None
        if self.profile in SCALE_FREE:
            base, phases = 1.0, None
        else:
            # A path of no turn takes the shape of unit limits (whichever are set).
            phases = least_phases(self.profile, *self.scaled_limits()) \
                if self.reach > NO_TURN else least_phases(
                    self.profile, *(None if self.limits[n] is None else 1.0
                                    for n, _, _ in LIMITS))
            if phases is None:
                need = 'max_acceleration' if self.profile == 'trapezoidal' else \
                    'max_acceleration or max_jerk'
                fail('duration', f'least time with profile {self.profile} needs {need}',
                     'only ' + ', '.join(n for n, v in self.limits.items() if v is not None))
            base = phases.duration
        t = np.linspace(0.0, base, DENSE_SAMPLES)
        if phases is not None:
            # Each phase's ends (one-sided peaks sit there), just inside.
            edges = np.array([phases.tj, phases.ta - phases.tj, phases.ta])
            edges = np.concatenate([edges, base - edges])
            t = np.sort(np.concatenate([t, edges * (1 - 1e-7), edges * (1 + 1e-7)]))
            t = t[(t >= 0) & (t <= base)]
        _, omega, alpha, jerk, *_ = self.sample(t, base, phases)
        scale = 0.0
        for (name, _, order), peak in zip(LIMITS, self.peaks(omega, alpha, jerk)):
            if self.limits[name] is not None and peak > 0:
                scale = max(scale, (peak / self.limits[name]) ** (1 / order))
        if scale == 0 and self.reach > NO_TURN and self.profile == 'linear':
            # linear's α and jerk are zero between its jumps: they bound nothing.
            fail('duration', f'least time with profile {self.profile} needs max_velocity',
                 'only ' + ', '.join(n for n, v in self.limits.items() if v is not None))
        span = _on_grid(base * scale, rate)
        return span, None if phases is None else phases.scaled(span)

    def _moving_least(self):
        """
        Find the least span (s) of a spline from the moving start, by a search over spans.

        From a moving start a longer plan is not always within the limits (the start's rate,
        kept longer, swings wider), so the search is for the first span that keeps them: a
        round of spans about a guess finds it roughly (a range without one widens, shorter
        first), rounds of spans close about the estimate then bracket it, and between the
        two spans of a bracket each limit's peak/limit goes nearly as a power of the span.
        """
        guess = self._guess()
        if guess / 4 > MAX_DURATION:
            _too_long(f'about {guess:.3g} s or more with {_set_limits(self.limits)}')
        below, about, above = (guess * steps for steps in ROUGH_SPANS)
        spans, ratio, first = self._rough(about)
        for more in (below, above):
            if first and more is below:
                break
            if first is not None and more is above:
                break
            extra, extra_ratio, extra_first = self._rough(more)
            if more is below:
                shift = len(extra)
                spans, ratio = np.concatenate([extra, spans]), np.concatenate([extra_ratio, ratio])
                first = extra_first if extra_first is not None else \
                    None if first is None else first + shift
            elif extra_first is not None:
                first = len(spans) + extra_first
                spans, ratio = np.concatenate([spans, extra]), np.concatenate([ratio, extra_ratio])
        if first is None:
            self._no_plan()
        if first:
            low, high = spans[first - 1], spans[first]
            estimate = _crossing(spans, ratio, first)
        else:
            low, high = max(spans[0] / 4, MIN_DURATION), spans[0]
            estimate = spans[0]
        # Close spans about the estimate; off them, spans over what is left of the bracket
        # (low breaks a limit, high keeps them, as far as the rough grid tells).
        spans = estimate * CLOSE_SPANS
        fine = CLOSE_SPANS[1] / CLOSE_SPANS[0] * (1 + 1e-9)
        for _ in range(8):
            spans = np.maximum(spans, MIN_DURATION)
            ratio = self._ratios(spans, CLOSE_SAMPLES)
            first = _first_feasible(ratio)
            if first:
                estimate = _crossing(spans, ratio, first)
                if spans[first] / spans[first - 1] <= fine:
                    return estimate
                spans = estimate * CLOSE_SPANS
                continue
            if first is None:
                low = spans[-1]
                high = max(high, low * fine)
            else:
                if spans[0] <= MIN_DURATION:
                    return MIN_DURATION
                high = spans[0]
                low = min(low, high / fine)
            spans = np.geomspace(low, high, len(CLOSE_SPANS))
        self._no_plan()

    def _rough(self, spans):
        """
        Find each span's peak/limit on the rough grid, and the first that keeps the limits.

        Where the largest peak/limit dips close to 1 between spans before that one (or
        anywhere, if none keeps them), closer spans take the place of the lowest of the dip:
        spans that keep the limits can be fewer than the grid's spacing.

        Returns
        -------
        spans : ndarray, shape (B,)
        ratio : ndarray, shape (B, 3)
        first : int or None

        """
        spans = np.maximum(spans, MIN_DURATION)
        ratio = self._ratios(spans, ROUGH_SAMPLES, ROUGH_BETWEEN)
        for _ in range(16):
            first = _first_feasible(ratio)
            top = ratio.max(axis=1)
            end = len(spans) if first is None else first
            middle = top[1:end - 1]
            dips = np.flatnonzero((middle <= top[:end - 2]) & (middle <= top[2:end]) &
                                  (middle < ROUGH_DIP) &
                                  (spans[2:end] > spans[:end - 2] * (1 + 2e-3))) + 1 \
                if end > 2 else ()
            if not len(dips):
                return spans, ratio, first
            at = dips[np.argmin(top[dips])]
            closer = np.geomspace(spans[at - 1], spans[at + 1], 9)[1:-1]
            spans = np.concatenate([spans[:at], closer, spans[at + 1:]])
            ratio = np.concatenate([ratio[:at], self._ratios(closer, ROUGH_SAMPLES,
                                                             ROUGH_BETWEEN), ratio[at + 1:]])
        return spans, ratio, _first_feasible(ratio)

    def _no_plan(self):
        """Refuse a start state from which no plan keeps the limits."""
        velocity, acceleration = self.state
        fail('initial_velocity', 'no plan from this start state keeps the limits',
             f'|initial_velocity| = {np.linalg.norm(velocity):.6g}, '
             f'|initial_acceleration| = {np.linalg.norm(acceleration):.6g}')

    def _guess(self):
        """
        Guess the least span (s) of the moving start: the longest of one-limit bounds.

        The turn at rest at both ends with each limit alone (the peaks of the quintic), and
        the start's ω and α brought to a stop within the first segment's share of the span.
        """
        velocity, acceleration = self.state
        turn = max(self.reach, 1e-9)
        share = float(self._chart().fractions[1])
        stop = ((math.hypot(*velocity), 1), (math.hypot(*acceleration), 2))
        guesses = [1e-3]
        for (name, _, order), peak in zip(LIMITS, QUINTIC_PEAKS):
            limit = self.limits[name]
            if limit is not None:
                guesses.append(_root(peak * turn / limit, order))
                guesses += [_root(x / limit, order - k) / share for x, k in stop
                            if k < order and x > 0]
        return max(guesses)

    def _chart(self):
        """Return what every span of the moving start's spline shares (made once)."""
        if self._prepared is None:
            self._prepared = spline.prepare(self.quats, *self.state)
        return self._prepared

    def _ratios(self, spans, count, between=True):
        """
        Find each limit's peak/limit of each span (B, 3), on ``count`` samples a segment.

        ``between``: the peaks between the samples found closely
        (:func:`~orient_traj.spline.peaks`); each limit keeps a margin (``SEARCH_MARGIN``),
        which the plan checks after. A limit not set has 0.
        """
        if self._divisors is None:
            self._divisors = np.array([math.inf if self.limits[name] is None else
                                       self.limits[name] * (1 - SEARCH_MARGIN)
                                       for name, _, _ in LIMITS])
        velocity, acceleration = self.state
        return spline.peaks(self.quats, spans, velocity, acceleration, count,
                            prepared=self._chart(), between=between) / self._divisors


def _on_spline(curve, u, *rates):
    """Sample a :class:`~orient_traj.spline.Spline` as :meth:`_Path.sample` returns it."""
    seg, local = curve.where(u)
    return (*curve.sample(u, *rates), None, None, seg, local)


def _root(x, order):
    """x^(1/order) for x >= 0, inf where x overflows (a limit of 5e-324)."""
    return x ** (1 / order) if math.isfinite(x) else math.inf


def _first_feasible(ratio):
    """Index of the first span whose every ratio (B, 3) is at most 1, or None."""
    good = np.flatnonzero(ratio.max(axis=1) <= 1)
    return int(good[0]) if len(good) else None


def _crossing(spans, ratio, first):
    """
    Find the span where the last limit comes within, between ``spans[first - 1]`` and ``first``.

    Each limit over at the shorter span has its peak/limit nearly a power of the span
    between the two: the latest of their crossings of 1.
    """
    low, high = float(spans[first - 1]), float(spans[first])
    share = 0.0
    for over, under in zip(ratio[first - 1].tolist(), ratio[first].tolist()):
        if over > 1:
            r0 = math.log(over)
            share = max(share, r0 / (r0 - math.log(max(under, 1e-300))))
    return low * (high / low) ** share


def _check_limit(name, limit, peak, unit, method, profile, least):
    if limit is not None and peak > limit * (1 + LIMIT_TOLERANCE):
        change = 'lengthen the duration, or ask for the least time' if not least else \
            'raise the limit'
        fail(name, f'the plan must stay within {limit:g} {unit}',
             f'{method} with profile {profile} peaks at {peak:.6g} {unit} ({change})')
