"""Trajectories: ω, α, profiles, sampling rules, properties and the paper's Table 1."""
import json
import re
import subprocess
import sys
import tracemalloc
import warnings

from hypothesis import given, settings, strategies as st
import numpy as np
import orient_traj as ot
from orient_traj.trajectory import parse_keys
import pytest
import quaternion  # numpy-quaternion: w, x, y, z order
from scipy.spatial.transform import Rotation

METHODS = ('lin_euler', 'lin_matrix', 'lerp', 'slerp', 'squad')
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
TABLE1_GOAL = 'euler_WUW(0, 2.3562, -pi/2)'
PROPERTY = settings(derandomize=True, max_examples=60, deadline=None, database=None)


def plan(*args, **kwargs):
    """Plan with gimbal-lock warnings silenced (lin_euler may pass near a lock)."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UserWarning)
        return ot.plan(*args, **kwargs)


def same_rotation(a, b, atol):
    """Return whether xyzw quaternions a and b are the same rotation (q ~ -q)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return min(np.abs(a - b).max(), np.abs(a + b).max()) <= atol


def angle_between(a, b):
    """Return the rotation angle between xyzw quaternions a and b (accurate near 0)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    minus, plus = np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1)
    return 4 * np.arctan2(np.minimum(minus, plus), np.maximum(minus, plus))


def numerical_omega(q, dt):
    """Return ω = 2·q̇·q* (parent frame) by central differences, for samples 1..N-2."""
    qn = quaternion.as_quat_array(np.roll(q, 1, axis=1))
    dq = quaternion.as_quat_array(np.roll((q[2:] - q[:-2]) / (2 * dt), 1, axis=1))
    return quaternion.as_float_array(2 * dq * np.conjugate(qn[1:-1]))[:, 1:]


def chordal_v(q):
    """Return the paper's V for the interior samples: mean distance to both neighbours."""
    d = np.linalg.norm(np.diff(q, axis=0), axis=1)
    return (d[:-1] + d[1:]) / 2


def numbers_in(message):
    """Return every number written in message."""
    return [float(m) for m in re.findall(r'[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?', message)]


# --- ω and α against numerical derivatives -----------------------------------------------------

CASES = [
    ('slerp', 'quintic', 'rpy(0.2, -0.3, 0.1)', 'euler_ZXZ(1.0, 2.0, -0.5)', ()),
    ('slerp', 'linear', 'rpy(0.2, -0.3, 0.1)', 'euler_ZXZ(1.0, 2.0, -0.5)', ()),
    ('lerp', 'linear', 'rpy(0, 0, 0)', TABLE1_GOAL, ()),
    ('lerp', 'cubic', 'rpy(0.5, 0, 0)', 'rpy(-1, 1, 2)', ()),
    ('lin_euler', 'linear', 'euler_WUW(0, 0, 0)', TABLE1_GOAL, ()),
    ('lin_euler', 'quintic', 'rpy(0, 0, 0)', 'rpy(2, 0.7, -1)', ()),
    ('lin_matrix', 'linear', 'rpy(0, 0, 0)', TABLE1_GOAL, ()),
    ('lin_matrix', 'trapezoidal', 'rpy(0.1, 0.2, 0.3)', 'rpy(1, -0.5, 1.5)', ()),
    ('squad', 'linear', 'rpy(0, 0, 0)', 'rpy(0.3, 1.2, 2.0)',
     ('rpy(0.8, 0.2, 0.1)', 'euler_ZXZ(0.4, 1.0, 0.2)')),
    ('squad', 'quintic', 'rpy(0, 0, 0)', 'rpy(0.3, 1.2, 2.0)', ('rpy(0.8, 0.2, 0.1)',)),
]


def smooth_samples(traj, profile, via):
    """
    Mask the interior samples away from where α jumps (profile phases, squad waypoints).

    There q is only C¹, so central differences straddling the jump are O(dt) off.
    """
    keep = np.ones(len(traj.t) - 2, dtype=bool)
    if profile == 'trapezoidal':
        jumps = np.linalg.norm(np.diff(traj.angular_acceleration, axis=0), axis=1)
        for i in np.argsort(jumps)[-4:]:
            keep[max(0, i - 3):i + 3] = False
    for text in via:
        q = ot.parse_orientation(text)
        inner = traj.quaternions[1:-1]
        idx = int(np.argmin(np.minimum(np.linalg.norm(inner - q, axis=1),
                                       np.linalg.norm(inner + q, axis=1))))
        keep[max(0, idx - 3):idx + 4] = False
    return keep


def fine_plan(method, profile, start, goal, via):
    """Plan on the fine grid the derivative checks use: 4001 samples over 2 s."""
    traj = plan(start, goal, waypoints=list(via), method=method, profile=profile, samples=4001,
                duration=2.0)
    assert np.allclose(np.diff(traj.t), 2.0 / 4000, rtol=1e-9)
    return traj, 2.0 / 4000


@pytest.mark.parametrize('method,profile,start,goal,via', CASES)
def test_omega_is_the_derivative_of_the_quaternions(method, profile, start, goal, via):
    traj, dt = fine_plan(method, profile, start, goal, via)
    assert traj.angular_velocity.shape == (4001, 3)
    want = numerical_omega(traj.quaternions, dt)
    scale = max(1.0, np.abs(want).max())
    err = np.abs(traj.angular_velocity[1:-1] - want).max(axis=1)
    keep = smooth_samples(traj, profile, via)
    # Central differences are O(dt²) ~ 1e-6 here; a wrong ω is off by O(1).
    assert err[keep].max() <= 1e-5 * scale, f'max |ω − 2 q̇ q*| = {err[keep].max():.3g}'
    assert err.max() <= 1e-2 * scale, f'max |ω − 2 q̇ q*| = {err.max():.3g} at a kink'


@pytest.mark.parametrize('method,profile,start,goal,via', CASES)
def test_alpha_is_the_derivative_of_omega(method, profile, start, goal, via):
    traj, dt = fine_plan(method, profile, start, goal, via)
    assert traj.angular_acceleration.shape == (4001, 3)
    want = (traj.angular_velocity[2:] - traj.angular_velocity[:-2]) / (2 * dt)
    scale = max(1.0, np.abs(want).max())
    err = np.abs(traj.angular_acceleration[1:-1] - want).max(axis=1)
    keep = smooth_samples(traj, profile, via)
    assert err[keep].max() <= 1e-4 * scale, f'max |α − dω/dt| = {err[keep].max():.3g}'


@pytest.mark.parametrize('method,profile,start,goal,via', CASES)
def test_omega_is_analytic_not_differenced(method, profile, start, goal, via):
    # ω and α are functions of t alone: 5 coarse samples must carry the fine plan's values
    # at the same instants (differencing samples could not).
    fine, _ = fine_plan(method, profile, start, goal, via)
    coarse = plan(start, goal, waypoints=list(via), method=method, profile=profile, samples=5,
                  duration=2.0)
    idx = np.arange(5) * 1000
    assert np.allclose(coarse.t, fine.t[idx], atol=1e-15)
    assert np.allclose(coarse.quaternions, fine.quaternions[idx], atol=1e-12)
    assert np.allclose(coarse.angular_velocity, fine.angular_velocity[idx], atol=1e-10)
    assert np.allclose(coarse.angular_acceleration, fine.angular_acceleration[idx], atol=1e-9)


def test_omega_is_in_the_parent_frame_hand_value():
    # From 90° about x, turn 60° about the *parent* z: ω = (0, 0, π/3) rad/s over 1 s.
    q0 = Rotation.from_euler('x', 90, degrees=True)
    q1 = Rotation.from_euler('z', 60, degrees=True) * q0
    traj = plan(q0.as_quat(), q1.as_quat(), method='slerp', samples=11)
    assert np.allclose(traj.angular_velocity, [0, 0, np.pi / 3], atol=1e-12)
    assert np.allclose(traj.angular_acceleration, 0, atol=1e-12)
    traj = plan(q0.as_quat(), q1.as_quat(), method='slerp', samples=11, duration=2.0)
    assert np.allclose(traj.angular_velocity, [0, 0, np.pi / 6], atol=1e-12)


def test_squad_is_c1_at_waypoints():
    traj = plan('rpy(0, 0, 0)', 'rpy(0.3, 1.2, 2.0)',
                waypoints=['rpy(0.8, 0.2, 0.1)', 'euler_ZXZ(0.4, 1.0, 0.2)'], method='squad',
                samples=3 * 200 + 1)
    omega = traj.angular_velocity
    jumps = np.linalg.norm(np.diff(omega, axis=0), axis=1)
    typical = np.median(jumps)
    # Across each waypoint ω changes no more than between ordinary neighbours (no kink).
    for k in (200, 400):
        assert jumps[k - 1] < 10 * typical + 1e-9 and jumps[k] < 10 * typical + 1e-9
    slerp = plan('rpy(0, 0, 0)', 'rpy(0.3, 1.2, 2.0)',
                 waypoints=['rpy(0.8, 0.2, 0.1)', 'euler_ZXZ(0.4, 1.0, 0.2)'], method='slerp',
                 samples=3 * 200 + 1)
    slerp_jumps = np.linalg.norm(np.diff(slerp.angular_velocity, axis=0), axis=1)
    assert slerp_jumps[199:201].max() > 100 * typical, 'slerp is only C⁰ at waypoints'


# --- profiles ----------------------------------------------------------------------------------

THETA = 2.0


def z_turn(profile, n=401, duration=2.0, **kwargs):
    """Slerp from identity to THETA about z: s(t) = angle / THETA, ω = ṡ·THETA along z."""
    goal = f'rotation_vector(0, 0, {THETA!r})'
    traj = plan(IDENTITY, goal, method='slerp', profile=profile, samples=n, duration=duration,
                **kwargs)
    s = 2 * np.arctan2(np.linalg.norm(traj.quaternions[:, :3], axis=1),
                       np.abs(traj.quaternions[:, 3])) / THETA
    return traj, s


@pytest.mark.parametrize('profile,shape', [
    ('linear', lambda x: x),
    ('cubic', lambda x: 3 * x ** 2 - 2 * x ** 3),
    ('quintic', lambda x: 10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5),
])
def test_polynomial_profiles(profile, shape):
    traj, s = z_turn(profile)
    tau = traj.t / traj.duration
    assert s[0] == 0.0 and abs(s[-1] - 1) < 1e-14
    assert np.all(np.diff(s) > 0)
    # cubic / quintic are the unique polynomials with those end conditions.
    assert np.allclose(s, shape(tau), atol=1e-12)
    w = traj.angular_velocity
    assert np.allclose(w[:, :2], 0, atol=1e-12)
    dshape = np.gradient(shape(tau), tau, edge_order=2) / traj.duration * THETA
    assert np.allclose(w[:, 2], dshape, atol=1e-3)
    if profile != 'linear':
        assert np.allclose(w[[0, -1]], 0, atol=1e-12), 'zero end velocity'
    if profile == 'quintic':
        assert np.allclose(traj.angular_acceleration[[0, -1]], 0, atol=1e-12), 'zero end α'
    if profile == 'cubic':
        want = (6 - 12 * tau[[0, -1]]) / traj.duration ** 2 * THETA
        assert np.allclose(traj.angular_acceleration[[0, -1], 2], want, atol=1e-9)


def test_profiles_tuple():
    assert tuple(ot.PROFILES)[:4] == ('linear', 'cubic', 'quintic', 'trapezoidal')


def test_trapezoidal_shape():
    traj, s = z_turn('trapezoidal', n=601)
    assert s[0] == 0.0 and abs(s[-1] - 1) < 1e-14 and np.all(np.diff(s) > 0)
    speed = traj.angular_velocity[:, 2]
    assert np.allclose(speed[[0, -1]], 0, atol=1e-12), 'starts and ends at rest'
    peak = int(np.argmax(speed))
    assert np.all(np.diff(speed[:peak + 1]) >= -1e-12)
    assert np.all(np.diff(speed[peak:]) <= 1e-12)
    acc = traj.angular_acceleration[:, 2]
    levels = np.unique(np.round(acc / np.abs(acc).max(), 9))
    assert len(levels) <= 3, f'trapezoidal α takes +a, 0, -a only, got {levels}'
    assert np.isclose(np.trapezoid(speed, traj.t), THETA, rtol=1e-4)


# The first three are feasible but tighter than the default shape (thirds: 1.5 rad/s,
# 2.25 rad/s² for this turn); the last is loose.
@pytest.mark.parametrize('v_max,a_max', [(1.45, 2.6), (1.2, None), (None, 2.1), (5.0, 20.0)])
def test_trapezoidal_respects_limits(v_max, a_max):
    traj, s = z_turn('trapezoidal', n=801, max_velocity=v_max, max_acceleration=a_max)
    assert abs(s[-1] - 1) < 1e-14 and np.all(np.diff(s) > 0)
    w = np.linalg.norm(traj.angular_velocity, axis=1)
    a = np.linalg.norm(traj.angular_acceleration, axis=1)
    if v_max is not None:
        assert w.max() <= v_max * (1 + 1e-9), (w.max(), v_max)
        assert traj.metrics['max_angular_velocity'] <= v_max * (1 + 1e-9)
    if a_max is not None:
        assert a.max() <= a_max * (1 + 1e-9), (a.max(), a_max)


def test_trapezoidal_impossible_limits_refused_or_respected():
    # 2 rad in 2 s cannot be done at 0.5 rad/s: refuse naming the limit, or stay within it.
    try:
        traj, s = z_turn('trapezoidal', max_velocity=0.5)
    except ot.OrientationError as err:
        assert str(err).startswith('max_velocity'), str(err)
    else:
        assert np.linalg.norm(traj.angular_velocity, axis=1).max() <= 0.5 * (1 + 1e-9)
        assert abs(s[-1] - 1) < 1e-14


@pytest.mark.parametrize('name,value', [('max_velocity', -1.0), ('max_velocity', 0.0),
                                        ('max_acceleration', float('nan')),
                                        ('max_acceleration', -2.0)])
def test_bad_limits_named(name, value):
    with pytest.raises(ot.OrientationError, match='^' + name):
        plan(IDENTITY, 'rpy(0, 0, 1)', profile='trapezoidal', **{name: value})


# --- samples / duration / rate ------------------------------------------------------------------

def test_samples_alone_span_one_second():
    traj = plan('rpy(0, 0, 0)', 'rpy(0, 0, 1)', samples=11)
    assert np.allclose(traj.t, np.linspace(0, 1, 11), atol=1e-15)
    assert traj.duration == 1.0 and traj.rate is None and len(traj.quaternions) == 11


def test_samples_with_duration():
    traj = plan('rpy(0, 0, 0)', 'rpy(0, 0, 1)', samples=7, duration=3.0)
    assert np.allclose(traj.t, np.linspace(0, 3, 7), atol=1e-15) and traj.duration == 3.0


@pytest.mark.parametrize('duration,rate,n', [(1.0, 30.0, 31), (0.99, 10.0, 11), (2.04, 10.0, 21),
                                             (2.0, 50.0, 101), (0.1, 1000.0, 101)])
def test_duration_and_rate_stream_rule(duration, rate, n):
    goal = 'rpy(0.1, 0.2, 1.0)'
    traj = plan('rpy(0, 0, 0)', goal, duration=duration, rate=rate)
    assert len(traj.t) == n == round(duration * rate) + 1
    assert np.allclose(traj.t, np.arange(n) / rate, rtol=1e-15, atol=0)
    assert traj.duration == pytest.approx((n - 1) / rate, rel=1e-15)
    assert traj.rate == rate
    assert same_rotation(traj.quaternions[-1], ot.parse_orientation(goal), 1e-12)
    assert same_rotation(traj.quaternions[0], IDENTITY, 1e-15)
    # The path is planned over (N-1)/f: slerp's constant ω is path angle / that span.
    w = np.linalg.norm(traj.angular_velocity, axis=1)
    assert np.allclose(w, traj.metrics['path_angle'] / ((n - 1) / rate), rtol=1e-9)


def test_numpy_and_int_arguments_are_accepted():
    traj = plan('rpy(0, 0, 0)', 'rpy(0, 0, 1)', samples=np.int64(11), duration=2)
    assert len(traj.t) == 11 and traj.t[-1] == 2.0
    traj = plan('rpy(0, 0, 0)', 'rpy(0, 0, 1)', duration=np.float64(1.0), rate=np.int32(10),
                waypoints=('rpy(0, 0, 0.5)',))
    assert len(traj.t) == 11 and np.allclose(traj.t, np.arange(11) / 10)


def test_all_three_agreeing_is_accepted():
    traj = plan('rpy(0, 0, 0)', 'rpy(0, 0, 1)', samples=31, duration=1.0, rate=30.0)
    assert len(traj.t) == 31 and np.allclose(traj.t, np.arange(31) / 30.0)


@pytest.mark.parametrize('kwargs', [{'samples': 31, 'rate': 30.0},
                                    {'samples': 30, 'duration': 1.0, 'rate': 30.0},
                                    {'samples': 100, 'duration': 2.0, 'rate': 10.0}])
def test_disagreeing_combinations_refused(kwargs):
    with pytest.raises(ot.OrientationError) as info:
        plan('rpy(0, 0, 0)', 'rpy(0, 0, 1)', **kwargs)
    message = str(info.value)
    assert re.match(r'^(samples|duration|rate)\b', message) and '\n' not in message, message
    assert str(kwargs['samples']) in message, message


@pytest.mark.parametrize('name,value', [
    ('samples', 0), ('samples', 1), ('samples', -5), ('samples', 2.5), ('samples', 'ten'),
    ('duration', 0.0), ('duration', -1.0), ('duration', float('nan')), ('duration', float('inf')),
    ('rate', 0.0), ('rate', -5.0), ('rate', float('nan')),
])
def test_bad_sampling_values_named(name, value):
    kwargs = {name: value}
    if name == 'rate':
        kwargs['duration'] = 1.0
    with pytest.raises(ot.OrientationError) as info:
        plan('rpy(0, 0, 0)', 'rpy(0, 0, 1)', **kwargs)
    message = str(info.value)
    assert message.startswith(name), message
    assert repr(value) in message or str(value) in message, message


def test_max_samples_refused_before_allocating():
    assert isinstance(ot.MAX_SAMPLES, int) and ot.MAX_SAMPLES >= 100_000
    huge = ({'samples': ot.MAX_SAMPLES + 1}, {'samples': 10 ** 15},
            {'duration': 1e6, 'rate': 1e6}, {'samples': 10 ** 12, 'duration': 1e6, 'rate': 1e6})
    for kwargs in huge:
        tracemalloc.start()
        try:
            with pytest.raises(ot.OrientationError) as info:
                plan('rpy(0, 0, 0)', 'rpy(0, 0, 1)', **kwargs)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert re.match(r'^(samples|duration|rate)\b', str(info.value)), str(info.value)
        assert str(ot.MAX_SAMPLES) in str(info.value).replace(',', '').replace('_', '')
        assert peak < 2_000_000, f'{kwargs}: {peak} bytes allocated before refusing'


# --- inputs named in errors ---------------------------------------------------------------------

R0, R1 = 'rpy(0, 0, 0)', 'rpy(0, 0, 1)'


@pytest.mark.parametrize('start,goal,kwargs,name', [
    ('rpy(0, 0)', R1, {}, 'start'),
    (R0, 'quaternion(0, 0, 0, 0)', {}, 'goal'),
    (R0, R1, {'waypoints': ['rpy(0, 0, 0.5)', 'foo(1)']}, r'waypoints\[1\]'),
    (R0, R1, {'waypoints': ['quaternion(0, 0, 0, 3)']}, r'waypoints\[0\]'),
    (np.zeros(4), R1, {}, 'start'),
    (IDENTITY, np.array([0.0, 0.0, np.nan, 1.0]), {}, 'goal'),
    (np.ones(3), R1, {}, 'start'),
    (R0, R1, {'method': 'bogus'}, 'method'),
    (R0, R1, {'profile': 'bogus'}, 'profile'),
    (R0, R1, {'method': 'lin_euler', 'euler_seq': 'XXY'}, 'euler_seq'),
])
def test_plan_errors_name_the_input(start, goal, kwargs, name):
    with pytest.raises(ot.OrientationError, match='^' + name):
        plan(start, goal, **kwargs)


KEY_RULE = 'orientation must be text or one (4,) quaternion x, y, z, w'


@pytest.mark.parametrize('value,shown', [
    (['a', 'b', 'c', 'd'], "['a', 'b', 'c', 'd']"),
    ([None, 0.0, 0.0, 1.0], '[None, 0.0, 0.0, 1.0]'),
    ([[0.0, 0.0], [1.0]], '[[0.0, 0.0], [1.0]]'),
    (b'abcd', "b'abcd'"),
    # numpy alone would drop the imaginary part (a warning) and plan to (0, 0, 0, 1).
    (np.array([0, 0, 1j, 1]), 'array([0.+0.j, 0.+0.j, 0.+1.j, 1.+0.j])'),
    ([0.0, 0.0, 1j, 1.0], '[0.0, 0.0, 1j, 1.0]'),
])
@pytest.mark.parametrize('where', ['start', 'goal', 'waypoints[0]'])
def test_keys_that_are_not_real_numbers_are_refused_in_one_line(value, shown, where):
    keys = {'start': IDENTITY, 'goal': R1, 'waypoints': []}
    keys['waypoints' if where == 'waypoints[0]' else where] = \
        [value] if where == 'waypoints[0]' else value
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # no ComplexWarning on the way
        with pytest.raises(ot.OrientationError) as info:
            plan(keys['start'], keys['goal'], waypoints=keys['waypoints'])
    assert str(info.value) == f'{where}: {KEY_RULE}: {shown}'


@pytest.mark.parametrize('convert', [
    lambda v: ot.to_quaternion('quaternion', v), lambda v: ot.from_quaternion(v, 'rpy')])
def test_conversions_refuse_what_is_not_real_numbers(convert):
    for value in (['a', 'b', 'c', 'd'], np.array([0, 0, 1j, 1]), [[0, 0, 0, 1], [0, 1]]):
        with warnings.catch_warnings():
            warnings.simplefilter('error')
            with pytest.raises(ot.OrientationError, match=r'values must be real numbers: '):
                convert(value)
    # Numbers as Python objects of any real kind still are numbers.
    from fractions import Fraction
    np.testing.assert_allclose(ot.to_quaternion('quaternion', [Fraction(0), 0, 0, 1.0]),
                               IDENTITY)


class _Refuses:
    def __array__(self, *args, **kwargs):
        raise RuntimeError('no array here')


def _nested(depth):
    value = [0.0]
    for _ in range(depth):
        value = [value]
    return value


@pytest.mark.parametrize('value,shown', [
    # Written out, the array's repr would run over two lines.
    (np.array([[0, 0, 1j, 1], [0, 0, 0, 1]]), 'complex128 array of shape (2, 4)'),
    ([0.0, 0.0, np.complex64(1j), 1.0], '[0.0, 0.0, np.complex64(1j), 1.0]'),
    (_nested(5000), '[[[[...]]]]'),
    (bytearray(b'\0\0\1\0'), "bytearray(b'\\x00\\x00\\x01\\x00')"),
    ([False, False, True, False], '[False, False, True, False]'),
    (np.ma.masked_array([0.0, 0.0, 1.0, 0.0], mask=[0, 0, 1, 0]), None),
    (_Refuses(), None),
])
def test_keys_numpy_would_misread_are_refused_in_one_line(value, shown):
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        with pytest.raises(ot.OrientationError) as info:
            plan(IDENTITY, value)
    text = str(info.value)
    assert text.startswith(f'goal: {KEY_RULE}: ') and '\n' not in text, text
    if shown is not None:
        assert text == f'goal: {KEY_RULE}: {shown}'


def test_a_masked_array_without_masked_entries_is_its_data():
    goal = np.ma.masked_array([0.0, 0.0, 1.0, 0.0], mask=[0, 0, 0, 0])
    np.testing.assert_array_equal(plan(IDENTITY, goal).keys[-1], [0.0, 0.0, 1.0, 0.0])


def test_a_batch_names_its_first_row_that_is_not_numbers():
    rows = [[0.0, 0.0, 0.0, 1.0]] * 1000
    with pytest.raises(ot.OrientationError) as info:
        ot.to_quaternion('quaternion', rows[:700] + [[0.0, 0.0, None, 1.0]] + rows[701:])
    assert str(info.value) == 'values[700]: values must be real numbers: [0.0, 0.0, None, 1.0]'
    with pytest.raises(ot.OrientationError) as info:
        ot.from_quaternion(np.array(rows[:3] + [[0, 0, 1j, 1]], dtype=complex), 'rpy')
    assert str(info.value).startswith('quaternion[3]: values must be real numbers: array([0')


def test_a_batch_names_the_row_that_holds_text_not_the_first():
    # numpy writes every row of such a list as text; the row that was text is named.
    with pytest.raises(ot.OrientationError) as info:
        ot.to_quaternion('quaternion', [[0, 0, 0, 1], [0, 0, 'x', 1]])
    assert str(info.value) == "values[1]: values must be real numbers: [0, 0, 'x', 1]"
    # One orientation's values are not rows: the whole is named.
    with pytest.raises(ot.OrientationError) as info:
        ot.to_quaternion('quaternion', [0, 0, 'x', 1])
    assert str(info.value) == "values: values must be real numbers: [0, 0, 'x', 1]"


class _Tensor:
    """A value whose conversion to an array raises, with a reason worth showing."""

    def __array__(self, *args, **kwargs):
        raise TypeError("can't convert cuda:0 device type tensor to numpy")


def test_a_refusal_says_why_the_value_did_not_convert():
    with pytest.raises(ot.OrientationError) as info:
        plan(IDENTITY, _Tensor())
    assert str(info.value).endswith(
        "(TypeError: can't convert cuda:0 device type tensor to numpy)"), str(info.value)


@pytest.mark.parametrize('value', [
    ([0.5] * 3_000_000, [1] * 10, 'x'),          # written out: 15 MB
    [0.0, 0.0, 'x' * 10_000, 1.0],
    [0, 0, type('Shown', (), {'__repr__': lambda self: 'a\x1b[2Jb\nc'})(), 1],
])
def test_a_refused_value_is_shown_short_printable_and_on_one_line(value):
    with pytest.raises(ot.OrientationError) as info:
        plan(value, R1)
    text = str(info.value)
    assert '\n' not in text and '\x1b' not in text and len(text) < 400, text


@pytest.mark.parametrize('euler_seq', ['', None])
@pytest.mark.parametrize('method', ['slerp', 'lin_euler'])
def test_an_empty_euler_seq_is_no_sequence(euler_seq, method):
    # The command line's --euler-seq '' and the API's default alike.
    traj = plan(R0, 'rpy(0, 0, 1.5)', euler_seq=euler_seq, method=method, samples=5)
    assert traj.euler_seq == ('xyz' if method == 'lin_euler' else None)


@pytest.mark.parametrize('flag', [0, 1, None, np.bool_(True), False])
def test_orthonormalize_takes_what_means_yes_or_no(flag):
    assert len(plan(IDENTITY, R1, samples=5, orthonormalize=flag)) == 5


def test_a_memoryview_of_floats_is_numbers():
    goal = np.array([0.0, 0.0, 1.0, 0.0])
    np.testing.assert_array_equal(plan(IDENTITY, memoryview(goal)).keys[-1], goal)


def test_object_values_leave_the_warning_filters_as_they_were():
    from fractions import Fraction
    before = list(warnings.filters)
    np.testing.assert_array_equal(
        ot.to_quaternion('quaternion', [Fraction(0)] * 3 + [Fraction(1)]), IDENTITY)
    assert warnings.filters == before


@pytest.mark.parametrize('name', ['duration', 'rate', 'max_velocity'])
@pytest.mark.parametrize('value', [10 ** 400, 2 ** 1024])
def test_ints_beyond_any_float_are_refused_in_one_line(name, value):
    kwargs = {'duration': 1.0, name: value}
    if name == 'rate':
        kwargs = {'duration': None, 'max_velocity': 1.0, 'rate': value}
    with pytest.raises(ot.OrientationError) as info:
        plan(IDENTITY, R1, **kwargs)
    text = str(info.value)
    # Its digits are shown as far as a message quotes a value.
    assert text.startswith(f'{name}: must be a finite number > 0: ') and '...' in text and \
        len(text) < 150, text


@pytest.mark.parametrize('waypoints', [{'rpy(0, 0, 2)', 'rpy(0, 0, -2)'},
                                       {'rpy(0, 0, 2)': 1}, np.array(5), 7, b'rpy'])
def test_waypoints_without_an_order_or_length_are_refused(waypoints):
    with pytest.raises(ot.OrientationError, match='^waypoints: must be a list of orientations: '):
        plan(IDENTITY, R1, waypoints=waypoints)


def test_waypoints_as_an_array_or_a_mixed_list_are_planned():
    rows = np.array([[0.0, 0.0, 0.2, 0.98], [0.0, 0.0, 0.4, 0.9165]])
    rows /= np.linalg.norm(rows, axis=1)[:, None]
    by_array = plan(IDENTITY, R1, waypoints=rows, samples=9)
    by_list = plan(IDENTITY, R1, waypoints=[rows[0], 'quaternion(0, 0, 0.4, 0.9165)'],
                   samples=9)
    np.testing.assert_allclose(by_array.keys, by_list.keys, atol=1e-15)


def _waypoint_forms(rows):
    """Write the same waypoints as an array, a list of arrays, lists of numbers and text."""
    return {'array': rows, 'arrays': list(rows), 'lists': [list(r) for r in rows],
            'text': [f'quaternion({", ".join(repr(float(x)) for x in r)})' for r in rows]}


def test_quaternion_waypoints_in_one_array_are_the_keys_they_are_one_by_one():
    # Arrays of float quaternions are checked at once; numbers and text one by one.
    rows = Rotation.random(300, random_state=8).as_quat()
    rows[::7] *= 1.004  # within the unit-norm tolerance: normalised
    keys = {form: parse_keys(IDENTITY, R1, waypoints)
            for form, waypoints in _waypoint_forms(rows).items()}
    expected = rows / np.linalg.norm(rows, axis=1)[:, None]
    for form, parsed in keys.items():
        assert len(parsed) == len(rows) + 2
        got = np.array([k.quaternion for k in parsed[1:-1]])
        np.testing.assert_allclose(got, expected, atol=2e-16, err_msg=form)
        assert all(k.position.shape == (3,) and not k.position.any() and k.moved == 0
                   for k in parsed)
    np.testing.assert_array_equal(
        [k.quaternion for k in keys['array']], [k.quaternion for k in keys['lists']])


@pytest.mark.parametrize('bad', [[0, 0, 0, 2.0], [0, 0, 0, 0.0], [np.nan, 0, 0, 1],
                                 [0, np.inf, 0, 1], [1e308, 1e308, 0, 0]])
def test_a_bad_row_of_quaternion_waypoints_is_named_alike_in_every_form(bad):
    rows = Rotation.random(6, random_state=9).as_quat()
    rows[4] = bad
    said = set()
    for form, waypoints in _waypoint_forms(rows).items():
        if form == 'text' and not np.isfinite(bad).all():
            continue  # text has no nan or inf
        with pytest.raises(ot.OrientationError) as info:
            parse_keys(IDENTITY, R1, waypoints)
        said.add(str(info.value))
    text, = said
    assert text.startswith('waypoints[4]: '), text


@pytest.mark.parametrize('kwargs,name', [
    ({'method': np.array(['slerp', 'lerp'])}, 'method'),
    ({'profile': np.array(['linear'])}, 'profile'),
    ({'method': 'lin_euler', 'euler_seq': np.array(['x', 'y'])}, 'euler_seq'),
    ({'euler_seq': 0}, 'euler_seq'),
    ({'orthonormalize': 'no'}, 'orthonormalize'),
    ({'orthonormalize': np.array([0, 1])}, 'orthonormalize'),
])
def test_options_of_the_wrong_type_are_refused_in_one_line(kwargs, name):
    with pytest.raises(ot.OrientationError) as info:
        plan(IDENTITY, R1, **kwargs)
    assert str(info.value).startswith(f'{name}: ') and '\n' not in str(info.value)


@pytest.mark.parametrize('call', [lambda: ot.to_quaternion(5, IDENTITY),
                                  lambda: ot.from_quaternion(IDENTITY, None)])
def test_a_kind_that_is_no_text_is_refused(call):
    with pytest.raises(ot.OrientationError, match='kind must be a string'):
        call()


@pytest.mark.parametrize('value', [np.array([0, 0, 0.6j, 0.8]), [0, 0, 0.6j, 0.8],
                                   ['a', 'b', 'c', 'd'], [None, 0, 0, 1]])
def test_format_orientation_refuses_what_is_not_real_numbers(value):
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        with pytest.raises(ot.OrientationError, match='^quaternion: format takes one '):
            ot.format_orientation(value, 'rpy')
    assert ot.format_orientation([0, 0, 0.6, 0.8], 'rpy', precision=np.int64(3)) == \
        'rpy(0, 0, 1.287)'


def test_orthonormalize_reaches_plan():
    paper = 'matrix(0, 1, 0, {h}, 1, -{h}, -{h}, 0, -{h})'.format(h=repr(float(np.sqrt(0.5))))
    with pytest.raises(ot.OrientationError, match='^goal: matrix is not a rotation'):
        plan('rpy(0, 0, 0)', paper, samples=5)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        traj = ot.plan('rpy(0, 0, 0)', paper, samples=5, orthonormalize=True)
    assert np.all(np.isfinite(traj.quaternions))


def test_import_needs_no_ros_plotting_or_scipy():
    # Importing the core must not import rclpy (or matplotlib); scipy is test-only.
    code = ('import sys, orient_traj as ot; ot.plan("rpy(0, 0, 0)", "rpy(0, 0, 1)", samples=5); '
            'print(sorted(m for m in ("rclpy", "matplotlib", "scipy", "quaternion") '
            'if m in sys.modules))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert out.stdout.strip() == '[]', out.stdout


# --- outputs: csv, dict, positions -------------------------------------------------------------

def test_csv_dict_and_positions():
    traj = plan('rpy(0, 0, 0)', TABLE1_GOAL, samples=9)
    lines = traj.to_csv().strip().splitlines()
    assert lines[0] == 't,qx,qy,qz,qw,wx,wy,wz,speed'
    table = np.array([[float(x) for x in line.split(',')] for line in lines[1:]])
    want = np.column_stack([traj.t, traj.quaternions, traj.angular_velocity, traj.speed])
    assert table.shape == (9, 9) and np.allclose(table, want, rtol=1e-15, atol=1e-15)
    # Strict JSON (no NaN/Infinity), also for a motionless plan.
    for t in (traj, plan('rpy(0, 0, 1)', 'rpy(0, 0, 1)', samples=4)):
        assert isinstance(json.loads(json.dumps(t.to_dict(), allow_nan=False)), dict)
    assert traj.positions.shape == (9, 3) and np.array_equal(traj.positions, np.zeros((9, 3)))
    assert traj.method == 'slerp' and traj.profile == 'linear'


def test_positions_come_from_4x4_matrices():
    start = 'matrix(1, 0, 0, 1, 0, 1, 0, 2, 0, 0, 1, 3, 0, 0, 0, 1)'
    goal = 'matrix(0, -1, 0, -1, 1, 0, 0, 0, 0, 0, 1, 0.5, 0, 0, 0, 1)'
    traj = plan(start, goal, samples=11)
    assert traj.positions.shape == (11, 3)
    assert np.allclose(traj.positions[0], [1, 2, 3], atol=1e-15)
    assert np.allclose(traj.positions[-1], [-1, 0, 0.5], atol=1e-15)
    assert np.all(np.isfinite(traj.positions))


def test_speed_is_the_papers_v():
    traj = plan('rpy(0, 0, 0)', TABLE1_GOAL, method='lerp', samples=30)
    assert traj.speed.shape == (30,)
    assert np.allclose(traj.speed[1:-1], chordal_v(traj.quaternions), rtol=1e-12, atol=0)
    d = np.linalg.norm(traj.quaternions[1] - traj.quaternions[0])
    assert traj.speed[0] == pytest.approx(d) or traj.speed[0] == pytest.approx(d / 2)


# --- hypothesis properties ---------------------------------------------------------------------

unit_quaternions = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 4).map(np.array).filter(
    lambda q: np.linalg.norm(q) > 0.2).map(lambda q: q / np.linalg.norm(q))
ROUND_TRIP_KINDS = ['quaternion', 'quaternion_wxyz', 'matrix', 'rpy', 'rpy_deg', 'axis_angle',
                    'axis_angle_deg', 'rotation_vector', 'rotation_vector_deg', 'euler_ZXZ',
                    'euler_xyz', 'euler_YZY_deg', 'euler_zyx', 'euler_WVW']


@PROPERTY
@given(q=unit_quaternions, kind=st.sampled_from(ROUND_TRIP_KINDS))
def test_property_round_trips(q, kind):
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UserWarning)
        values = ot.from_quaternion(q, kind)
        back = ot.to_quaternion(kind, values)
        text = ot.format_orientation(q, kind)
        parsed = ot.parse_orientation(text)
    assert np.all(np.isfinite(values))
    # Within 1e-6 rad of gimbal lock the answer is that close, not exact.
    assert same_rotation(back, q, 2e-6 if 'euler' in kind else 1e-10), (values, back)
    assert same_rotation(parsed, q, 2e-6 if 'euler' in kind else 1e-12), (text, parsed)


@PROPERTY
@given(q0=unit_quaternions, q1=unit_quaternions, method=st.sampled_from(METHODS),
       profile=st.sampled_from(['linear', 'cubic', 'quintic', 'trapezoidal']),
       n=st.integers(2, 60))
def test_property_unit_endpoints_continuity(q0, q1, method, profile, n):
    traj = plan(q0, q1, method=method, profile=profile, samples=n)
    q = traj.quaternions
    assert q.shape == (n, 4)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12, rtol=0)
    assert same_rotation(q[0], q0, 1e-9) and same_rotation(q[-1], q1, 1e-9)
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) >= 0), 'sign flip between samples'
    for name in ('angular_velocity', 'angular_acceleration', 'speed'):
        assert np.all(np.isfinite(getattr(traj, name))), name


@PROPERTY
@given(points=st.lists(unit_quaternions, min_size=3, max_size=6), method=st.sampled_from(METHODS),
       k=st.integers(1, 12))
def test_property_waypoints_are_samples(points, method, k):
    segments = len(points) - 1
    traj = plan(points[0], points[-1], waypoints=points[1:-1], method=method,
                samples=k * segments + 1)
    q = traj.quaternions
    for i, p in enumerate(points):
        assert same_rotation(q[k * i], p, 1e-9), (i, q[k * i], p)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12, rtol=0)
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) >= 0), 'sign flip between samples'
    assert np.all(np.isfinite(traj.angular_velocity))


@PROPERTY
@given(q0=unit_quaternions, q1=unit_quaternions, n=st.integers(4, 200),
       duration=st.floats(0.1, 10))
def test_property_slerp_speed_constant(q0, q1, n, duration):
    traj = plan(q0, q1, method='slerp', samples=n, duration=duration)
    theta = angle_between(q0, q1)
    v = traj.speed[1:-1]
    assert np.allclose(v, v.mean(), rtol=1e-9, atol=1e-15)
    w = np.linalg.norm(traj.angular_velocity, axis=1)
    assert np.allclose(w, theta / duration, rtol=1e-9, atol=1e-12)
    if theta > 1e-6:
        assert traj.metrics['speed_spread'] == pytest.approx(1.0, abs=1e-9)


# --- the paper's Table 1 -----------------------------------------------------------------------

def test_table1_start_is_identity_in_every_form():
    for text in ('matrix(1, 0, 0, 0, 1, 0, 0, 0, 1)', 'euler_WUW(0, 0, 0)', 'rpy(0, 0, 0)',
                 'quaternion_wxyz(1, 0, 0, 0)', 'axis_angle(0.0707, 0.7071, 0.7071, 0)'):
        assert same_rotation(ot.parse_orientation(text), IDENTITY, 1e-15), text


def test_table1_goal_every_printed_form_is_the_same_rotation():
    goal = ot.parse_orientation(TABLE1_GOAL)
    # The printed quaternion (s, q1, q2, q3), to its 3 decimals.
    wxyz = ot.from_quaternion(goal, 'quaternion_wxyz')
    wxyz = wxyz * np.sign(wxyz[0])
    # The paper cut rather than rounded (0.27060 is printed 0.270): within 1e-3 each.
    assert np.allclose(wxyz, [0.270, 0.653, 0.653, -0.270], atol=1e-3, rtol=0)
    printed = ot.parse_orientation('quaternion_wxyz(0.270, 0.653, 0.653, -0.270)')
    assert angle_between(printed, goal) < 2e-3
    # The printed rotation pair, to its 4 decimals.
    pair = ot.from_quaternion(goal, 'axis_angle')
    assert np.array_equal(np.round(pair, 4), [0.6786, 0.6786, -0.2811, 2.5936])
    printed = ot.parse_orientation('axis_angle(0.6786, 0.6786, -0.2811, 2.5936)')
    assert angle_between(printed, goal) < 3e-4
    # 2.3562 is 3π/4 rounded.
    exact = ot.parse_orientation('euler_WUW(0, 3*pi/4, -pi/2)')
    assert angle_between(exact, goal) < 1e-4
    # The cut RPY (π/4, π/2) is pitch and yaw; the roll lost to the cut is π.
    rpy = ot.from_quaternion(goal, 'rpy')
    assert abs(abs(rpy[0]) - np.pi) < 1e-4
    assert np.allclose(rpy[1:], [np.pi / 4, np.pi / 2], atol=1e-4)
    # The true matrix: the printed one with 0 in the centre.
    h = float(np.sqrt(0.5))
    true = ot.parse_orientation(f'matrix(0, 1, 0, {h!r}, 0, {-h!r}, {-h!r}, 0, {-h!r})')
    assert angle_between(true, goal) < 1e-4


def test_table1_printed_matrix_rejected_with_the_message():
    h = repr(float(np.sqrt(0.5)))
    with pytest.raises(ot.OrientationError) as info:
        ot.parse_orientation(f'matrix(0, 1, 0, {h}, 1, -{h}, -{h}, 0, -{h})', name='goal')
    message = str(info.value)
    assert message.startswith('goal: matrix is not a rotation'), message
    assert any(abs(n - np.sqrt(3)) < 0.01 for n in numbers_in(message)), message
    assert re.search(r'1e-3|0\.001', message), message


@pytest.mark.parametrize('method,start,goal,samples,check', [
    ('slerp', 'quaternion_wxyz(1, 0, 0, 0)', TABLE1_GOAL, 100, lambda x: abs(x - 1) <= 1e-9),
    ('lerp', 'quaternion_wxyz(1, 0, 0, 0)', TABLE1_GOAL, 100, lambda x: x > 1.2),
    ('lin_euler', 'euler_WUW(0, 0, 0)', TABLE1_GOAL, 50, lambda x: abs(x - 1) <= 1e-6),
    ('lin_euler', 'rpy(0, 0, 0)', 'rpy(pi, 0.7853981633974483, 1.5707963267948966)', 50,
     lambda x: x > 1.05),
])
def test_table1_speed_spread_claims(method, start, goal, samples, check):
    traj = plan(start, goal, method=method, samples=samples)
    v = chordal_v(traj.quaternions)
    spread = v.max() / v.min()
    assert check(spread), f'{method}: V spread {spread}'
    assert traj.metrics['speed_spread'] == pytest.approx(spread, rel=1e-9)


def test_table1_lin_euler_rpy_from_the_goal_as_given():
    # The goal as the paper gives it (WUW), interpolated in RPY angles: not constant speed.
    traj = plan('rpy(0, 0, 0)', TABLE1_GOAL, method='lin_euler', euler_seq='xyz', samples=50)
    assert traj.metrics['speed_spread'] > 1.05
    a1 = Rotation.from_quat(ot.parse_orientation(TABLE1_GOAL)).as_euler('xyz')
    h = np.linspace(0, 1, 50)[:, None]
    # The goal's roll is π exactly, which rounding may give as +π (scipy) or −π: either path.
    paths = [Rotation.from_euler('xyz', h * (a1 * [s, 1, 1])).as_quat() for s in (1, -1)]
    assert any(all(same_rotation(a, b, 1e-9) for a, b in zip(traj.quaternions, want))
               for want in paths)


def test_euler_seq_accepts_the_name_rpy():
    # The default sequence is called `rpy`: the same name must be accepted.
    a = plan('rpy(0, 0, 0)', TABLE1_GOAL, method='lin_euler', euler_seq='rpy', samples=20)
    b = plan('rpy(0, 0, 0)', TABLE1_GOAL, method='lin_euler', euler_seq='xyz', samples=20)
    assert np.allclose(a.quaternions, b.quaternions, atol=1e-15)


def test_table1_metrics():
    traj = plan('quaternion_wxyz(1, 0, 0, 0)', TABLE1_GOAL, method='slerp', samples=100)
    names = {'path_angle', 'max_angular_velocity', 'max_angular_acceleration', 'speed_spread',
             'orthonormality_defect'}
    assert names <= set(traj.metrics)
    assert all(isinstance(traj.metrics[k], float) for k in names)
    assert traj.metrics['path_angle'] == pytest.approx(2.5936, abs=1e-4)
    assert traj.metrics['max_angular_velocity'] == pytest.approx(traj.metrics['path_angle'],
                                                                 rel=1e-9)
    assert traj.metrics['max_angular_acceleration'] == pytest.approx(0.0, abs=1e-9)
    assert traj.metrics['orthonormality_defect'] == 0.0
    lin = plan('quaternion_wxyz(1, 0, 0, 0)', TABLE1_GOAL, method='lin_matrix', samples=100)
    # The paper's "collapse": the middle element-wise blend is far from a rotation.
    assert lin.metrics['orthonormality_defect'] > 0.5
