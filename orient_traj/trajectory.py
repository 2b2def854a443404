"""Planning: from start, waypoints and goal to a sampled :class:`Trajectory` with ω, α, j, V."""
from dataclasses import dataclass, field
import io
import json
from typing import Any, Sequence

import numpy as np
import numpy.typing as npt

from orient_traj import interpolate
from orient_traj.errors import fail, limit_text, shown
from orient_traj.jet import Jet
from orient_traj.rotations.euler import check_sequence, euler_from_quaternion
from orient_traj.rotations.kinds import parse_kind, to_quaternion
from orient_traj.rotations.quaternion import quaternion_conjugate, quaternion_multiply
from orient_traj.text import format_orientation, Orientation, parse_spec
from orient_traj.timing import accel_time, check_profile, path_parameter

METHODS = ('lin_euler', 'lin_matrix', 'lerp', 'slerp', 'squad')
MAX_SAMPLES = 2_000_000
MAX_WAYPOINTS = 10_000
DEFAULT_SAMPLES = 100
# Durations and rates whose squares, reciprocals and products stay far from overflow: the
# profiles divide by T² (up to 1e12 /s² at 1 µs) and N = T·rate + 1 is counted exactly.
MIN_DURATION = 1e-6
MAX_DURATION = 1e6
MIN_RATE = 1e-6
MAX_RATE = 1e6
# The largest max_velocity (rad/s) and max_acceleration (rad/s²), as the node's descriptors.
MAX_LIMIT = 1e9
CSV_COLUMNS = ('t', 'qx', 'qy', 'qz', 'qw', 'wx', 'wy', 'wz', 'speed')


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
    if method not in METHODS:
        fail('method', 'must be one of ' + ', '.join(METHODS), shown(method))
    return method


def _positive(name, value, low=0.0, high=None, unit=''):
    """Return ``value`` as a float if it is a finite number > 0 within [low, high]."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not np.isfinite(value) or value <= 0:
        fail(name, 'must be a finite number > 0', repr(value))
    value = float(value)
    if value < low or (high is not None and value > high):
        bounds = (f'from {limit_text(low)} to {limit_text(high)}' if low else
                  f'at most {limit_text(high)}')
        fail(name, f'must be {bounds} {unit}'.rstrip(), repr(value))
    return value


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
    if np.shape(value) != (4,):
        fail(name, 'orientation must be text or one (4,) quaternion x, y, z, w',
             repr(value) if np.ndim(value) == 0 else f'shape {np.shape(value)}')
    q = to_quaternion('quaternion', value, name=name)
    return Orientation(parse_kind('quaternion'), q, q, np.zeros(3), 0.0)


def parse_keys(start, goal, waypoints=(), orthonormalize=False):
    """Parse start, waypoints and goal into :class:`~orient_traj.text.Orientation` keys."""
    if isinstance(waypoints, (str, bytes)) or not hasattr(waypoints, '__len__'):
        fail('waypoints', 'must be a list of orientations', repr(waypoints))
    if len(waypoints) > MAX_WAYPOINTS:
        fail('waypoints', f'at most {MAX_WAYPOINTS} waypoints', f'got {len(waypoints)}')
    keys = [_key(start, 'start', orthonormalize)]
    keys += [_key(w, f'waypoints[{i}]', orthonormalize) for i, w in enumerate(waypoints)]
    keys.append(_key(goal, 'goal', orthonormalize))
    return keys


def _euler_sequence(keys, euler_seq):
    if euler_seq:
        if isinstance(euler_seq, str) and euler_seq.lower() == 'rpy':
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


def _segment_angles(keys):
    rel = quaternion_multiply(quaternion_conjugate(keys[:-1]), keys[1:])
    return 2 * np.arctan2(np.linalg.norm(rel[:, :3], axis=-1), np.abs(rel[:, 3]))


def _norms(a):
    return np.sqrt(np.einsum('ij,ij->i', a, a))


def chordal_speed(quaternions, chords=None):
    """Compute the paper's V per sample: mean ‖q_i − q_j‖ over its neighbours j."""
    d = _norms(np.diff(quaternions, axis=0)) if chords is None else chords
    if d.size == 0:
        return np.zeros(len(quaternions))
    return (np.concatenate([d[:1], d]) + np.concatenate([d, d[-1:]])) / 2


def _spread(speed):
    inner = speed[1:-1] if len(speed) > 2 else speed
    top, bottom = float(inner.max()), float(inner.min())
    if top <= 1e-12:
        return 1.0  # no motion (start = goal): a constant speed of zero
    return top / bottom if bottom > 0 else float('inf')


def plan(start: str | npt.ArrayLike, goal: str | npt.ArrayLike, *,
         waypoints: Sequence[str | npt.ArrayLike] = (), method: str = 'slerp',
         profile: str = 'linear', samples: int | None = None, duration: float | None = None,
         rate: float | None = None, euler_seq: str | None = None, orthonormalize: bool = False,
         max_velocity: float | None = None,
         max_acceleration: float | None = None) -> Trajectory:
    """
    Plan an orientation trajectory from ``start`` through ``waypoints`` to ``goal``.

    Parameters
    ----------
    start, goal : str or array_like, shape (4,)
        Orientation text (README, Orientation text) or a unit quaternion x, y, z, w.
    waypoints : sequence of str or array_like, keyword-only
        Orientations in between; every segment gets the same share of the path.
    method : str, keyword-only
        ``lin_euler``, ``lin_matrix``, ``lerp``, ``slerp`` (default) or ``squad``.
    profile : str, keyword-only
        ``linear`` (default), ``cubic``, ``quintic`` or ``trapezoidal``.
    samples : int, optional, keyword-only
        Alone: N samples over 1 s; with ``duration``: N samples over [0, duration].
    duration : float, optional, keyword-only
        s, from ``MIN_DURATION`` (1e-6) to ``MAX_DURATION`` (1e6). With ``rate``:
        N = round(duration·rate) + 1 samples at t_i = i/rate.
    rate : float, optional, keyword-only
        Hz, from ``MIN_RATE`` (1e-6) to ``MAX_RATE`` (1e6).
    euler_seq : str, optional, keyword-only
        The sequence of ``lin_euler`` (default: the one start or goal was written in,
        else ``xyz`` = rpy).
    orthonormalize : bool, keyword-only
        Project non-orthonormal matrices (det > 0) onto SO(3) instead of refusing them.
    max_velocity, max_acceleration : float, optional, keyword-only
        Limits on |ω| (rad/s) and |α| (rad/s²), > 0 and at most ``MAX_LIMIT`` (1e9).
        ``trapezoidal`` is shaped by them; every profile is checked against them and refused
        if it exceeds them.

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
    if euler_seq:
        # Checked whatever the method, so that a mistyped sequence is never silently unused.
        _euler_sequence((), euler_seq)
    v_max = None if max_velocity is None else _positive('max_velocity', max_velocity,
                                                        high=MAX_LIMIT, unit='rad/s')
    a_max = None if max_acceleration is None else _positive('max_acceleration',
                                                            max_acceleration,
                                                            high=MAX_LIMIT, unit='rad/s²')
    t, span, rate = sample_times(samples, duration, rate)
    keys = parse_keys(start, goal, waypoints, orthonormalize)
    quats = interpolate.shortest_path(np.array([k.quaternion for k in keys]))
    segments = len(keys) - 1

    ta = None
    if profile == 'trapezoidal':
        reach = segments * float(_segment_angles(quats).max())
        ta = accel_time(span, None if v_max is None or reach == 0 else v_max / reach,
                        None if a_max is None or reach == 0 else a_max / reach)
        if ta is None:
            fail('max_velocity' if v_max is not None else 'max_acceleration',
                 'limits too low to turn the path in the duration',
                 f'{reach:.4g} rad in {span:.4g} s with max_velocity={v_max}, '
                 f'max_acceleration={a_max}')
    s, ds, dds, ddds = path_parameter(t, span, profile, ta)
    seg, local = interpolate.segments(segments, s)
    h = Jet(local, ds * segments, dds * segments, ddds * segments)

    seq = defect = det = None
    if method == 'lin_matrix':
        q, omega, alpha, jerk, defect, det = interpolate.lin_matrix(quats, seg, h)
    elif method == 'slerp':
        q, omega, alpha, jerk = interpolate.slerp_kinematics(quats, seg, h)
    else:
        if method == 'lin_euler':
            seq = _euler_sequence(keys, euler_seq)
            qj = interpolate.lin_euler(_euler_keys(keys, seq), seq, seg, h)
        else:
            qj = getattr(interpolate, method)(quats, seg, h)
        q, omega, alpha, jerk = interpolate.kinematics(qj)
    q /= _norms(q)[:, None]

    pos = np.array([k.position for k in keys])
    # The weighted mean, clipped to its ends: finite whatever finite positions the keys have
    # (a + h·(b − a) overflows for a = −b = 1e308).
    a, b = pos[seg], pos[seg + 1]
    with np.errstate(over='ignore'):
        positions = np.clip((1 - h.v[:, None]) * a + h.v[:, None] * b, np.minimum(a, b),
                            np.maximum(a, b))
    chords = _norms(np.diff(q, axis=0))
    speed = chordal_speed(q, chords)
    w_norm = _norms(omega)
    a_norm = _norms(alpha)
    j_norm = _norms(jerk)
    metrics = {
        # Unit quaternions θ apart (as rotations) are 2·sin(θ/4) apart as 4-vectors.
        'path_angle': float(4 * np.arcsin(np.minimum(chords / 2, 1.0)).sum()),
        'direct_angle': float(_segment_angles(quats[[0, -1]])[0]),
        'max_angular_velocity': float(w_norm.max()),
        'max_angular_acceleration': float(a_norm.max()),
        'max_angular_jerk': float(j_norm.max()),
        'speed_spread': _spread(speed),
        'orthonormality_defect': float(defect.max()) if defect is not None else 0.0,
    }
    _check_limit('max_velocity', v_max, metrics['max_angular_velocity'], 'rad/s', profile)
    _check_limit('max_acceleration', a_max, metrics['max_angular_acceleration'], 'rad/s²',
                 profile)
    return Trajectory(t=t, quaternions=q, angular_velocity=omega, angular_acceleration=alpha,
                      angular_jerk=jerk, speed=speed, positions=positions, keys=quats,
                      method=method, profile=profile, duration=span, rate=rate, euler_seq=seq,
                      matrix_defect=defect, matrix_det=det, metrics=metrics)


def _check_limit(name, limit, peak, unit, profile):
    if limit is not None and peak > limit * (1 + 1e-6):
        fail(name, f'the plan must stay within {limit:g} {unit}',
             f'profile {profile} peaks at {peak:.4g} {unit} (lengthen duration or use '
             'profile trapezoidal)')
