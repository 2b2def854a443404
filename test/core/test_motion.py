"""Motion limits, the least time and the s-curve, against ruckig, closed forms and the refusals."""
import math
import re
import warnings

from hypothesis import assume, given, settings, strategies as st
import numpy as np
import orient_traj as ot
from orient_traj import timing, trajectory
import pytest
from scipy.spatial.transform import Rotation
from support import ruckig_motion

PROPERTY = settings(derandomize=True, max_examples=30, deadline=None, database=None)
INF = math.inf
LIMITS = ('max_velocity', 'max_acceleration', 'max_jerk')
ORDER = {'max_velocity': 1, 'max_acceleration': 2, 'max_jerk': 3}
UNIT = {'max_velocity': 'rad/s', 'max_acceleration': 'rad/s²', 'max_jerk': 'rad/s³'}
RATE_OF = {'max_velocity': 'angular_velocity', 'max_acceleration': 'angular_acceleration',
           'max_jerk': 'angular_jerk'}
START_ROT = Rotation.from_euler('ZYX', [0.4, -0.3, 0.9])
TURN_AXIS = np.array([2.0, -1.0, 2.0]) / 3.0


def plan(*args, **kwargs):
    """Plan with gimbal-lock warnings silenced (lin_euler may pass near a lock)."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UserWarning)
        return ot.plan(*args, **kwargs)


def refusal(*args, **kwargs):
    """Return the message of the OrientationError that plan raises."""
    with pytest.raises(ot.OrientationError) as info:
        plan(*args, **kwargs)
    message = str(info.value)
    assert '\n' not in message, message
    return message


def ruckig_time(distance, velocity=None, acceleration=None, jerk=None):
    """Return the least duration, None meaning unbounded."""
    values = [INF if x is None else x for x in (velocity, acceleration, jerk)]
    return ruckig_motion(distance, *values).duration


def seven_steps(t, duration, ta, tj):
    """
    s, ṡ, s̈, s‴ of the rest-to-rest s-curve from 0 to 1 as a sum of jerk steps.

    The jerk is ±J on [0, t_j], [t_a − t_j, t_a] and the mirrored phases, 0 elsewhere: a
    step of size c_i at t_i adds c_i·J·(t − t_i)₊³/6 to s. J is whatever brings s(T) to 1.
    """
    steps = [(0.0, 1), (tj, -1), (ta - tj, -1), (ta, 1), (duration - ta, -1),
             (duration - ta + tj, 1), (duration - tj, 1)]

    def powers(x, k):
        return sum(c * np.maximum(x - at, 0.0) ** k / math.factorial(k) if k else
                   c * (x >= at) for at, c in steps)
    jerk = 1 / powers(np.array(duration), 3)
    return tuple(jerk * powers(t, k) for k in (3, 2, 1, 0))


def fixed_turn(angle, axis=TURN_AXIS):
    """Start and goal quaternions of a turn by ``angle`` about ``axis`` (body frame)."""
    goal = START_ROT * Rotation.from_rotvec(angle * np.asarray(axis) / np.linalg.norm(axis))
    return START_ROT.as_quat(), goal.as_quat()


def angle_from_start(traj):
    """Return the angle of each sample from the start (scipy)."""
    return (Rotation.from_quat(traj.quaternions[0]).inv() *
            Rotation.from_quat(traj.quaternions)).magnitude()


def chain(turns):
    """Keys q_0 = START_ROT, q_(k+1) = q_k ⊗ Exp(turn_k) (body-frame rotation vectors)."""
    rotation, keys = START_ROT, [START_ROT.as_quat()]
    for turn in turns:
        rotation = rotation * Rotation.from_rotvec(turn)
        keys.append(rotation.as_quat())
    return keys


def turn_angles(keys):
    """Return the angles between consecutive keys (scipy)."""
    rotations = Rotation.from_quat(keys)
    return (rotations[:-1].inv() * rotations[1:]).magnitude()


def peaks(traj):
    """Return the largest ‖ω‖, ‖α‖, ‖j‖ over the samples, from the arrays (not the metrics)."""
    return {name: float(np.linalg.norm(getattr(traj, RATE_OF[name]), axis=1).max())
            for name in LIMITS}


def within(traj, limits):
    """Whether every sample keeps every limit, with the relative tolerance of the plan."""
    top = peaks(traj)
    return all(top[name] <= value * (1 + trajectory.LIMIT_TOLERANCE)
               for name, value in limits.items())


def on_grid(traj):
    """Check that the samples are i/rate, the duration a whole number of periods."""
    steps = traj.duration * traj.rate
    assert abs(steps - round(steps)) < 1e-6 and len(traj) == round(steps) + 1
    np.testing.assert_allclose(traj.t, np.arange(len(traj)) / traj.rate, rtol=1e-12)


def one_period_less(traj):
    """Return the duration one sample period shorter than ``traj``'s."""
    return (len(traj) - 2) / traj.rate


axes = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 0.2)
angles = st.floats(0.05, 3.0)
log_values = st.floats(-1.0, 1.0).map(lambda x: 10.0 ** x)
optional = st.one_of(st.none(), log_values)
unit_quaternions = st.tuples(*[st.floats(-1, 1)] * 4).filter(
    lambda q: np.linalg.norm(q) > 0.2).map(lambda q: np.array(q) / np.linalg.norm(q))


# --- the timing module: the profiles of s -------------------------------------------------------

@PROPERTY
@given(duration=st.floats(0.1, 10.0), accel=st.floats(0.01, 0.5), jerk=st.floats(0.01, 0.5))
def test_scurve_of_s_is_seven_jerk_steps(duration, accel, jerk):
    """s(t) and its derivatives are the sum of the seven jerk steps, at rest at both ends."""
    ta = accel * duration
    phases = timing.Phases(duration, ta, jerk * ta)
    t = np.linspace(0.0, duration, 2001)
    got = timing.path_parameter(t, duration, 'scurve', phases)
    want = seven_steps(t, duration, phases.ta, phases.tj)
    # Not the jerk at the switch samples, where each side is right.
    switches = np.array([phases.tj, ta - phases.tj, ta, duration - ta,
                         duration - ta + phases.tj, duration - phases.tj])
    inside = np.abs(t[:, None] - switches).min(axis=1) > 1e-9 * duration
    for k, (value, expected) in enumerate(zip(got, want)):
        scale = np.abs(expected).max()
        mask = inside if k == 3 else slice(None)
        np.testing.assert_allclose(value[mask], expected[mask], atol=1e-9 * scale)
    s, ds, dds, _ = got
    assert (s[0], s[-1]) == (0.0, 1.0)
    assert np.abs([ds[0], ds[-1], dds[0], dds[-1]]).max() <= 1e-12 * np.abs(ds).max()
    # The peaks: ṡ in the cruise, s̈ from t_j to t_a − t_j, the jerk in the first phase.
    at = seven_steps(np.array([ta, phases.tj, 0.0]), duration, phases.ta, phases.tj)
    assert phases.peaks() == pytest.approx((at[1][0], at[2][1], at[3][2]), rel=1e-9)


@PROPERTY
@given(profile=st.sampled_from(['trapezoidal', 'scurve']), velocity=optional,
       acceleration=optional, jerk=optional)
def test_least_phases_are_ruckigs_optimum(profile, velocity, acceleration, jerk):
    """The least-time phases of s over 1 take Ruckig's time and peak within the limits."""
    phases = timing.least_phases(profile, velocity, acceleration, jerk)
    if profile == 'trapezoidal':
        jerk = None
    if acceleration is None and jerk is None:
        assert phases is None
        return
    if profile == 'scurve' and jerk is None:
        # Jerk phases of a fixed share: a trapezoid of the mean acceleration a·(1 − share).
        want = ruckig_time(1.0, velocity, acceleration * (1 - timing.JERK_SHARE))
        assert phases.tj == pytest.approx(timing.JERK_SHARE * phases.ta, rel=1e-12)
    else:
        want = ruckig_time(1.0, velocity, acceleration, jerk)
    assert phases.duration == pytest.approx(want, rel=1e-9)
    for peak, limit in zip(phases.peaks(), (velocity, acceleration, jerk)):
        assert limit is None or peak <= limit * (1 + 1e-9)


@PROPERTY
@given(profile=st.sampled_from(['trapezoidal', 'scurve']), velocity=optional,
       acceleration=log_values, jerk=optional, stretch=st.floats(0.3, 3.0))
def test_fill_phases_fills_the_duration_or_refuses(profile, velocity, acceleration, jerk,
                                                   stretch):
    """Shorter than the least time: None; else phases over the duration within the limits."""
    least = timing.least_phases(profile, velocity, acceleration, jerk)
    assume(abs(stretch - 1) > 1e-6)
    duration = least.duration * stretch
    phases = timing.fill_phases(profile, duration, velocity, acceleration, jerk)
    if stretch < 1:
        assert phases is None
        return
    assert phases.duration == duration and 0 < phases.ta <= duration / 2
    assert 0 <= phases.tj <= phases.ta / 2
    limits = (velocity, acceleration, jerk if profile == 'scurve' else None)
    for peak, limit in zip(phases.peaks(), limits):
        assert limit is None or peak <= limit * (1 + 1e-9)
    if profile == 'scurve' and jerk is not None:
        # The optimum, stretched: the same shares of the duration.
        assert (phases.ta / duration, phases.tj / duration) == pytest.approx(
            (least.ta / least.duration, least.tj / least.duration), rel=1e-12)


# --- the s-curve of a turn, worked out by hand --------------------------------------------------

def test_scurve_without_limits_accelerates_a_third_with_jerk_over_twelfths():
    """θ = 1.2 over T = 2: t_a = T/3, t_j = T/12; ‖ω‖ 1.5θ/T, ‖α‖ 6θ/T², ‖j‖ 72θ/T³."""
    angle, duration = 1.2, 2.0
    traj = plan(*fixed_turn(angle), method='slerp', profile='scurve', samples=2401,
                duration=duration)
    # dt = 1/1200: T/12 is sample 200, T/4 sample 600, T/3 sample 800, T/2 sample 1200.
    s = angle_from_start(traj) / angle
    np.testing.assert_allclose(s[[200, 600, 800, 1200]], [1 / 144, 19 / 144, 1 / 4, 1 / 2],
                               rtol=1e-9)
    np.testing.assert_allclose(s[::-1][[200, 600, 800]], 1 - np.array([1, 19, 36]) / 144,
                               rtol=1e-9)
    top = peaks(traj)
    assert top['max_velocity'] == pytest.approx(1.5 * angle / duration, rel=1e-12)
    assert top['max_acceleration'] == pytest.approx(6 * angle / duration ** 2, rel=1e-12)
    assert top['max_jerk'] == pytest.approx(72 * angle / duration ** 3, rel=1e-12)
    assert traj.metrics['max_angular_jerk'] == top['max_jerk']


SEVEN = {'angle': 1.0, 'max_velocity': 0.4, 'max_acceleration': 1.0, 'max_jerk': 4.0}
# Worked out: t_j = a/j = 0.25, t_a = t_j + v/a = 0.65, cruise θ/v − t_a = 1.85, T = 3.15.
SEVEN_PHASES = (0.25, 0.15, 0.25, 1.85, 0.25, 0.15, 0.25)
SEVEN_JERK = (4.0, 0.0, -4.0, 0.0, -4.0, 0.0, 4.0)


@pytest.mark.parametrize('stretch', [1, 2])
def test_scurve_has_seven_phases_worked_out_by_hand(stretch):
    """θ = 1, v = 0.4, a = 1, j = 4: the phases above (Ruckig's too); stretched by a duration."""
    motion = ruckig_motion(1.0, 0.4, 1.0, 4.0)
    np.testing.assert_allclose(motion.profiles[0][0].t, SEVEN_PHASES, atol=1e-12)
    np.testing.assert_allclose(motion.profiles[0][0].j, SEVEN_JERK, atol=1e-12)
    limits = {k: v for k, v in SEVEN.items() if k != 'angle'}
    duration = None if stretch == 1 else 3.15 * stretch
    traj = plan(*fixed_turn(SEVEN['angle']), method='slerp', profile='scurve', rate=200,
                duration=duration, **limits)
    assert traj.duration == pytest.approx(3.15 * stretch, abs=1e-12)
    assert len(traj) == 630 * stretch + 1
    axis = START_ROT.apply(TURN_AXIS)
    ends = np.cumsum((0,) + SEVEN_PHASES) * stretch
    for k, jerk in enumerate(SEVEN_JERK):
        middle = np.abs(traj.t - (ends[k] + ends[k + 1]) / 2).argmin()
        want = jerk / stretch ** 3 * axis
        np.testing.assert_allclose(traj.angular_jerk[middle], want, atol=1e-9)
    top = peaks(traj)
    assert (top['max_velocity'], top['max_acceleration'], top['max_jerk']) == pytest.approx(
        (0.4 / stretch, 1.0 / stretch ** 2, 4.0 / stretch ** 3), rel=1e-9)
    np.testing.assert_allclose(traj.angular_velocity[[0, -1]], 0.0, atol=1e-15)
    np.testing.assert_allclose(traj.angular_acceleration[[0, -1]], 0.0, atol=1e-12)


def test_least_scurve_with_jerk_alone_turns_a_radian_in_two_seconds():
    """θ = 1, j = 4: t_j = (θ/2j)^(1/3) = 0.5, T = 4·t_j = 2, ‖ω‖ = j·t_j² = 1, ‖α‖ = j·t_j = 2."""
    traj = plan(*fixed_turn(1.0), method='slerp', profile='scurve', rate=1000, max_jerk=4.0)
    assert len(traj) == 2001 and traj.duration == pytest.approx(2.0, abs=1e-12)
    top = peaks(traj)
    assert (top['max_velocity'], top['max_acceleration'], top['max_jerk']) == pytest.approx(
        (1.0, 2.0, 4.0), rel=1e-9)
    np.testing.assert_allclose(angle_from_start(traj)[[500, 1000, 1500]],
                               [4 * 0.5 ** 3 / 6, 0.5, 1 - 4 * 0.5 ** 3 / 6], rtol=1e-9)


def test_a_sample_where_two_phases_meet_takes_the_value_of_one_of_them():
    """
    No cruise (T = 2·t_a): at T/2 each profile has the value of the phases that meet there.

    The trapezoid's s̈ is +a or −a, never 0, and the s-curve's jerk −J, that of both sides.
    T = 2, t_a = 1: the trapezoid has a·t_a·(T − t_a) = 1, a = 1; the s-curve with t_j = 1/2
    has v = 1/(T − t_a) = 1, a = v/(t_a − t_j) = 2, J = a/t_j = 4, and −J on [1/2, 3/2].
    """
    t = np.array([0.5, 1.0, 1.5])
    _, _, dds, _ = timing.path_parameter(t, 2.0, 'trapezoidal', timing.Phases(2.0, 1.0))
    assert dds[0] == 1.0 and dds[2] == -1.0 and abs(dds[1]) == 1.0, dds
    _, _, _, ddds = timing.path_parameter(t, 2.0, 'scurve', timing.Phases(2.0, 1.0, 0.5))
    np.testing.assert_array_equal(ddds, [-4.0, -4.0, -4.0])


def test_jerk_alone_is_plus_or_minus_the_limit_at_every_sample():
    """θ = 1, j = 4, least time: the jerk is ±4 along the axis all the way (T/2 included)."""
    traj = plan(*fixed_turn(1.0), method='slerp', profile='scurve', rate=1000, max_jerk=4.0)
    along = traj.angular_jerk @ START_ROT.apply(TURN_AXIS)
    np.testing.assert_allclose(np.abs(along), 4.0, rtol=1e-9)
    assert along[1000] == pytest.approx(-4.0, rel=1e-9)


def test_scurve_without_max_jerk_gives_each_jerk_phase_a_quarter():
    """θ = 0.75, a = 1: a(1 − 1/4)·t_a² = θ gives t_a = 1, T = 2, t_j = 0.25, ‖j‖ = a/t_j = 4."""
    assert timing.JERK_SHARE == 0.25
    traj = plan(*fixed_turn(0.75), method='slerp', profile='scurve', rate=1000,
                max_acceleration=1.0)
    assert len(traj) == 2001
    top = peaks(traj)
    assert (top['max_velocity'], top['max_acceleration'], top['max_jerk']) == pytest.approx(
        (0.75, 1.0, 4.0), rel=1e-9)


# --- the least time against Ruckig --------------------------------------------------------------

def limit_sets(profile):
    """Random limits for ``profile``'s least time: the ones it needs, and maybe others."""
    if profile == 'trapezoidal':
        return st.fixed_dictionaries({'max_acceleration': log_values},
                                     optional={'max_velocity': log_values})
    return st.fixed_dictionaries({'max_jerk': st.floats(0.0, 2.0).map(lambda x: 10.0 ** x)},
                                 optional={'max_velocity': log_values,
                                           'max_acceleration': log_values})


def least_case(profile):
    return st.tuples(st.just(profile), limit_sets(profile))


def check_least_against(traj, want, limits):
    """Within 0.1 % of Ruckig's optimum, never below it, on the grid, every sample in limits."""
    on_grid(traj)
    assert want * (1 - 1e-6) <= traj.duration <= want * (1 + 1e-3) + 1 / traj.rate, \
        (traj.duration, want)
    assert within(traj, limits), (peaks(traj), limits)


@PROPERTY
@given(case=st.one_of(least_case('trapezoidal'), least_case('scurve')), axis=axes,
       angle=angles)
def test_least_time_of_a_turn_is_ruckigs(case, axis, angle):
    """Rest to rest with slerp: Ruckig's time over the angle, the same motion, rounded up."""
    profile, limits = case
    motion = ruckig_motion(angle, *(limits.get(name, INF) for name in LIMITS))
    want = motion.duration
    # About 10⁴ samples, the grid rounding at most 1e-4 of the time.
    rate = 1.0137e4 / want
    traj = plan(*fixed_turn(angle, axis), method='slerp', profile=profile, rate=rate,
                **limits)
    check_least_against(traj, want, limits)
    # The same motion: the angle and speed of Ruckig's, at the times scaled to the grid.
    k = want / traj.duration
    idx = np.linspace(0, len(traj) - 1, 60).astype(int)
    states = np.array([np.ravel(motion.at_time(t * k)[:2]) for t in traj.t[idx]])
    np.testing.assert_allclose(angle_from_start(traj)[idx], states[:, 0], atol=1e-6 * angle)
    speed = np.linalg.norm(traj.angular_velocity[idx], axis=1)
    np.testing.assert_allclose(speed, states[:, 1] * k, atol=1e-6 * states[:, 1].max())
    # Rounded up, not more: one period less does not turn the angle within the limits.
    message = refusal(*fixed_turn(angle, axis), method='slerp', profile=profile,
                      rate=rate, duration=one_period_less(traj), **limits)
    assert re.match(r'^max_(velocity|acceleration|jerk): ', message), message


@PROPERTY
@given(case=st.one_of(least_case('trapezoidal'), least_case('scurve')),
       turns=st.lists(st.tuples(axes, angles), min_size=2, max_size=4))
def test_least_time_through_waypoints_is_the_optimum_over_the_reach(case, turns):
    """With slerp each of K segments gets 1/K of s: Ruckig's time over K·max θ_k."""
    profile, limits = case
    vectors = [a * np.array(v) / np.linalg.norm(v) for v, a in turns]
    keys = chain(vectors)
    reach = len(turns) * max(a for _, a in turns)
    want = ruckig_time(reach, *(limits.get(name) for name in LIMITS))
    rate = 1.0137e4 / want
    traj = plan(keys[0], keys[-1], waypoints=keys[1:-1], method='slerp', profile=profile,
                rate=rate, **limits)
    check_least_against(traj, want, limits)


HAND = {
    # ṡ, |s̈|, |s‴| peaks of s(τ) per T, T², T³ (τ = t/T): linear τ; cubic 3τ² − 2τ³;
    # quintic 10τ³ − 15τ⁴ + 6τ⁵ (s̈ peaks at τ = 1/2 ∓ √3/6: 10/√3).
    'linear': (1.0, 0.0, 0.0), 'cubic': (1.5, 6.0, 12.0),
    'quintic': (1.875, 10 / math.sqrt(3), 60.0),
}


@pytest.mark.parametrize('profile', sorted(HAND))
@pytest.mark.parametrize('limits', [{'max_velocity': 0.7}, {'max_acceleration': 2.3},
                                    {'max_jerk': 9.1},
                                    {'max_velocity': 0.9, 'max_acceleration': 1.1,
                                     'max_jerk': 3.3}])
def test_least_time_of_the_scale_free_profiles_is_hand_derived(profile, limits):
    """T* = max(c₁θ/v, (c₂θ/a)^½, (c₃θ/j)^⅓): the profile's peaks, rounded up to the grid."""
    angle, rate = 1.3, 1000.0
    need = [(c * angle / limits[name]) ** (1 / ORDER[name])
            for c, name in zip(HAND[profile], LIMITS) if name in limits and c > 0]
    if not need:
        # linear turns with α = j = 0: only a velocity limit bounds its time.
        message = refusal(*fixed_turn(angle), method='slerp', profile=profile, rate=rate,
                          **limits)
        assert message == 'duration: least time with profile linear needs max_velocity: ' \
            f'only {", ".join(limits)}'
        return
    traj = plan(*fixed_turn(angle), method='slerp', profile=profile, rate=rate, **limits)
    # The least whole number of periods.
    assert len(traj) - 1 == math.ceil(max(need) * rate), (traj.duration, max(need))
    assert within(traj, limits)


@PROPERTY
@given(method=st.sampled_from(ot.METHODS), profile=st.sampled_from(ot.PROFILES),
       keys=st.lists(unit_quaternions, min_size=2, max_size=4),
       limits=st.fixed_dictionaries({}, optional={name: log_values for name in LIMITS}),
       fallback=log_values)
def test_least_time_keeps_every_limit_and_reaches_one(method, profile, keys, limits, fallback):
    """Every method and profile: each sample within the limits, and one of them reached."""
    if profile == 'trapezoidal':
        limits.setdefault('max_acceleration', fallback)
    elif not limits or (profile == 'scurve' and 'max_jerk' not in limits):
        limits.setdefault('max_acceleration', fallback)
    kwargs = {'waypoints': keys[1:-1], 'method': method, 'profile': profile, 'rate': 2000.0}
    # Keys that turn (no turn at all: test_a_turn_of_nothing_takes_one_period).
    assume(min(turn_angles(keys)) > 1e-6)
    if (method, profile) == ('slerp', 'linear') and 'max_velocity' not in limits:
        # α = j = 0 between the keys: nothing bounds the time.
        assert refusal(keys[0], keys[-1], **kwargs, **limits).startswith(
            'duration: least time with profile linear needs max_velocity: only ')
        return
    traj = plan(keys[0], keys[-1], **kwargs, **limits)
    on_grid(traj)
    assert within(traj, limits), (peaks(traj), limits)
    moved = traj.metrics['path_angle'] > 1e-6
    if moved and len(traj) > 100:
        # Shorter by a part in 10³ than this, a stretched copy would break a limit.
        top = peaks(traj)
        reached = max((top[name] / value) ** (1 / ORDER[name]) for name, value in
                      limits.items())
        assert reached >= (1 - 1 / (len(traj) - 1)) * (1 - 1e-3), (top, limits)


def test_a_turn_of_nothing_takes_one_period():
    """
    Start and goal one rotation, as equal quaternions or one rounding apart: one period.

    Unless the profile needs a limit that is not set (trapezoidal: max_acceleration; scurve:
    max_acceleration or max_jerk), which the refusal then names, never one that is set.
    """
    key = np.array([0.1, 0.7, 0.1, 0.7]) / np.linalg.norm([0.1, 0.7, 0.1, 0.7])
    apart = key + np.array([0.0, 0.0, 0.0, 1e-16])
    assert turn_angles([key, apart])[0] < 1e-12
    wrong = []
    for profile in ot.PROFILES:
        for limits in ({'max_velocity': 1.0}, {'max_acceleration': 1.0}, {'max_jerk': 1.0},
                       {'max_velocity': 1.0, 'max_acceleration': 1.0}):
            lacking = (profile == 'trapezoidal' and 'max_acceleration' not in limits) or \
                (profile == 'scurve' and not {'max_acceleration', 'max_jerk'} & set(limits))
            need = 'max_acceleration' if profile == 'trapezoidal' else \
                'max_acceleration or max_jerk'
            want = f'duration: least time with profile {profile} needs {need}: ' \
                f'only {", ".join(limits)}' if lacking else 'one period'
            for goal in (key, apart):
                try:
                    traj = plan(key, goal, method='lin_euler', profile=profile, rate=100.0,
                                **limits)
                    got = 'one period' if len(traj) == 2 else f'{len(traj)} samples'
                except ot.OrientationError as err:
                    got = str(err)
                if got != want:
                    wrong.append(f'{profile} {limits}: {got}')
    assert not wrong, '\n'.join(wrong)


@pytest.mark.parametrize('method', ['lerp', 'lin_matrix', 'lin_euler', 'squad'])
def test_least_time_reaches_a_limit_where_a_join_meets_a_phase_switch(method):
    """
    Two segments, trapezoidal, acceleration-limited: the join is at T/2, the switch too.

    There α jumps twice at once; the least time is set by the larger one-sided α (or j),
    which the samples on both sides approach: one of the limits is reached.
    """
    keys = chain([[0.9, 0.4, 0.0], [0.0, -0.3, 1.2]])
    limits = {'max_acceleration': 2.0, 'max_jerk': 15.0}
    traj = plan(keys[0], keys[-1], waypoints=keys[1:2], method=method, profile='trapezoidal',
                rate=20000.0, **limits)
    assert within(traj, limits)
    top = peaks(traj)
    reached = max((top[name] / value) ** (1 / ORDER[name]) for name, value in limits.items())
    assert reached >= 0.999, (method, traj.duration, top)


# --- limits with a duration: kept or refused ----------------------------------------------------

@PROPERTY
@given(method=st.sampled_from(ot.METHODS), profile=st.sampled_from(sorted(timing.SCALE_FREE)),
       keys=st.lists(unit_quaternions, min_size=2, max_size=4),
       factors=st.fixed_dictionaries({}, optional={name: st.floats(0.5, 1.5) for name in LIMITS}))
def test_limits_with_a_duration_hold_or_name_the_peak(method, profile, keys, factors):
    """Around the peaks of the plan without limits: kept as it is, or refused naming one."""
    kwargs = {'waypoints': keys[1:-1], 'method': method, 'profile': profile, 'samples': 801,
              'duration': 1.7}
    free = plan(keys[0], keys[-1], **kwargs)
    top = peaks(free)
    limits = {name: top[name] * factor for name, factor in factors.items() if top[name] > 0}
    assume(all(abs(top[name] / value - 1 - 1e-6) > 1e-4 for name, value in limits.items()))
    broken = [name for name in LIMITS
              if name in limits and top[name] > limits[name] * (1 + trajectory.LIMIT_TOLERANCE)]
    if not broken:
        traj = plan(keys[0], keys[-1], **kwargs, **limits)
        np.testing.assert_array_equal(traj.quaternions, free.quaternions)
        return
    name = broken[0]
    message = refusal(keys[0], keys[-1], **kwargs, **limits)
    head = (f'{name}: the plan must stay within {limits[name]:g} {UNIT[name]}: {method} with '
            f'profile {profile} peaks at {top[name]:.6g} {UNIT[name]} (')
    assert message.startswith(head) and message.endswith(')'), message


@PROPERTY
@given(method=st.sampled_from(ot.METHODS), profile=st.sampled_from(['trapezoidal', 'scurve']),
       keys=st.lists(unit_quaternions, min_size=2, max_size=4),
       limits=st.fixed_dictionaries({}, optional={name: log_values for name in LIMITS}))
def test_shaped_profiles_with_a_duration_keep_the_limits_or_refuse(method, profile, keys,
                                                                   limits):
    """Profiles trapezoidal and scurve, shaped by the limits: every sample within, or one line."""
    kwargs = {'waypoints': keys[1:-1], 'method': method, 'profile': profile, 'samples': 801,
              'duration': 2.3, **limits}
    try:
        traj = plan(keys[0], keys[-1], **kwargs)
    except ot.OrientationError as err:
        message = str(err)
        assert '\n' not in message
        name = message.split(':')[0]
        assert name in limits, message
        assert re.match(rf'^{name}: (limits too low to turn the path in the duration|the plan '
                        rf'must stay within {limits[name]:g} {UNIT[name]}): ', message), message
    else:
        assert within(traj, limits), (peaks(traj), limits)
        assert abs(traj.t[-1] - 2.3) < 1e-12 and len(traj) == 801


def test_limits_allow_one_part_in_a_million():
    """With slerp quintic ‖ω‖ peaks at 1.875θ/T at T/2: a limit 0.9e-6 below passes, 1.1e-6 not."""
    angle, duration = 1.1, 2.0
    peak = 1.875 * angle / duration
    kwargs = {'method': 'slerp', 'profile': 'quintic', 'samples': 1001, 'duration': duration}
    traj = plan(*fixed_turn(angle), max_velocity=peak / (1 + 0.9e-6), **kwargs)
    assert traj.metrics['max_angular_velocity'] == pytest.approx(peak, rel=1e-12)
    limit = peak / (1 + 1.1e-6)
    message = refusal(*fixed_turn(angle), max_velocity=limit, **kwargs)
    assert message.startswith(f'max_velocity: the plan must stay within {limit:g} rad/s: '
                              f'slerp with profile quintic peaks at {peak:.6g} rad/s ('), message


@pytest.mark.parametrize('profile,binding', [('trapezoidal', 'max_acceleration'),
                                             ('scurve', 'max_jerk')])
def test_too_short_a_duration_names_the_limit_that_binds(profile, binding):
    """A velocity limit nothing comes near is not the one to raise: the refusal names the other."""
    message = refusal(*fixed_turn(1.5), method='slerp', profile=profile, samples=101,
                      duration=1.0, max_velocity=1e6, **{binding: 0.5})
    assert message.startswith(f'{binding}: '), message


# --- bad input: one line naming the input, the rule and the value -------------------------------

R0, R1 = 'rpy(0, 0, 0)', 'rpy(0, 0, 1)'


@pytest.mark.parametrize('name', LIMITS)
@pytest.mark.parametrize('value,rule', [
    (-1.0, 'must be a finite number > 0: -1.0'), (0, 'must be a finite number > 0: 0'),
    (float('nan'), 'must be a finite number > 0: nan'),
    (float('inf'), 'must be a finite number > 0: inf'),
    (True, 'must be a finite number > 0: True'), ('2', "must be a finite number > 0: '2'"),
    ([1.0], 'must be a finite number > 0: [1.0]'),
    (2e9, 'must be at most 1e9 {unit}: 2000000000.0'),
])
def test_bad_limits_are_refused_in_one_line(name, value, rule):
    message = refusal(R0, R1, method='spline', profile='scurve', **{name: value})
    assert message == f'{name}: ' + rule.format(unit=UNIT[name])


VECTOR_RULE = 'must be three numbers x, y, z'
FINITE_RULE = 'must be finite numbers of at most 1e9 each'


@pytest.mark.parametrize('name', ['initial_velocity', 'initial_acceleration'])
@pytest.mark.parametrize('value,text', [
    ([1.0, 0.0], f'{VECTOR_RULE}: shape (2,)'),
    ([[1.0, 0.0, 0.0]], f'{VECTOR_RULE}: shape (1, 3)'),
    ([0.0] * 4, f'{VECTOR_RULE}: shape (4,)'), (1.0, f'{VECTOR_RULE}: shape ()'),
    (True, f'{VECTOR_RULE}: True'), ('abc', f"{VECTOR_RULE}: 'abc'"),
    ([1.0, 'x', 0.0], f"{VECTOR_RULE}: [1.0, 'x', 0.0]"),
    ([None, 0.0, 0.0], f'{VECTOR_RULE}: [None, 0.0, 0.0]'),
    # numpy alone would drop the imaginary part (a warning): a start silently at rest.
    (np.array([1j, 0.0, 0.0]), f'{VECTOR_RULE}: array([0.+1.j, 0.+0.j, 0.+0.j])'),
    ([0.0, float('nan'), 0.0], f'{FINITE_RULE}: [0.0, nan, 0.0]'),
    ([float('-inf'), 0.0, 0.0], f'{FINITE_RULE}: [-inf, 0.0, 0.0]'),
    ([2e9, 0.0, 0.0], f'{FINITE_RULE}: [2000000000.0, 0.0, 0.0]'),
])
def test_bad_start_states_are_refused_in_one_line(name, value, text):
    assert refusal(R0, R1, method='spline', **{name: value}) == f'{name}: {text}'


@pytest.mark.parametrize('method', [m for m in ot.METHODS if m != 'spline'])
@pytest.mark.parametrize('name', ['initial_velocity', 'initial_acceleration'])
def test_only_spline_starts_moving(method, name):
    message = refusal(R0, R1, method=method, **{name: [0.0, 0.2, 0.0]})
    assert message == f'{name}: only method spline starts moving: method {method}'
    # At rest is the default, whatever the method.
    rest = plan(R0, R1, method=method, **{name: np.zeros(3)})
    np.testing.assert_array_equal(rest.quaternions, plan(R0, R1, method=method).quaternions)


@pytest.mark.parametrize('profile', [p for p in ot.PROFILES if p != 'linear'])
def test_a_moving_start_is_timed_as_a_whole(profile):
    message = refusal(R0, R1, method='spline', profile=profile, initial_velocity=[0.1, 0, 0])
    assert message == 'profile: a moving start is timed as a whole: use profile linear: ' \
        f"'{profile}'"


@pytest.mark.parametrize('name,limit,norm', [('initial_velocity', 'max_velocity', 0.5),
                                             ('initial_acceleration', 'max_acceleration', 2.0)])
def test_a_start_state_beyond_its_limit_is_refused(name, limit, norm):
    """‖(3, 4, 0)·k‖ = 5k, against the limit of the same order, with its tolerance."""
    vector = np.array([3.0, 4.0, 0.0]) * norm / 5
    over = refusal(R0, R1, method='spline', duration=3.0, **{name: vector * 1.25,
                                                             limit: norm})
    assert over == f'{name}: must be within {limit}={norm:g}: |{name}| = {1.25 * norm:.6g}'
    # At the limit, within its tolerance, the start is accepted (the plan judged after).
    try:
        plan(R0, R1, method='spline', duration=30.0, **{name: vector * (1 + 5e-7),
                                                        limit: norm})
    except ot.OrientationError as err:
        assert not str(err).startswith(name), str(err)


@pytest.mark.parametrize('profile,limits,need', [
    ('trapezoidal', {'max_velocity': 1.0}, 'max_acceleration: only max_velocity'),
    ('trapezoidal', {'max_velocity': 1.0, 'max_jerk': 2.0},
     'max_acceleration: only max_velocity, max_jerk'),
    ('scurve', {'max_velocity': 1.0}, 'max_acceleration or max_jerk: only max_velocity'),
])
def test_least_time_without_the_limits_it_needs_names_duration(profile, limits, need):
    message = refusal(R0, R1, profile=profile, rate=100.0, **limits)
    assert message == f'duration: least time with profile {profile} needs {need}'


def test_least_time_refuses_samples_and_a_bad_rate():
    assert refusal(R0, R1, rate=100.0, samples=11, max_velocity=1.0) == \
        'samples: give samples with duration, or duration with rate, not samples with rate: ' \
        'samples=11, rate=100.0'
    assert refusal(R0, R1, rate=-1.0, max_velocity=1.0) == \
        'rate: must be a finite number > 0: -1.0'


def test_a_tighter_bound_on_duration_and_samples_refuses_before_sampling(monkeypatch):
    """max_duration and max_samples refuse from the duration alone: no sample is made."""
    sample = trajectory._Path.sample

    def dense_only(path, t, *args):
        # The least-time search's own dense samples, not the plan's.
        assert len(t) <= 2 * trajectory.DENSE_SAMPLES, 'the plan was sampled'
        return sample(path, t, *args)

    monkeypatch.setattr(trajectory._Path, 'sample', dense_only)
    turn = ('rpy(0, 0, 0)', 'rpy(0, 0, 3)')
    with pytest.raises(ot.OrientationError, match=re.escape(
            'duration: the least time must be at most 86400 s: at least 1e+05 s with '
            'max_velocity=3e-05')):
        ot.plan(*turn, rate=10.0, max_velocity=3e-5, max_duration=86400.0)
    # Within the bound of the turn at max_velocity, past it with the time to speed up.
    with pytest.raises(ot.OrientationError, match=re.escape(
            'duration: the least time must be at most 86400 s and 2000000 samples: 870')
            + r'\d\d s at 10 Hz'):
        ot.plan(*turn, rate=10.0, max_velocity=3 / 86000, max_acceleration=3 / 86000 / 1000,
                profile='trapezoidal', max_duration=86400.0)
    with pytest.raises(ot.OrientationError, match=re.escape(
            'duration: the least time must be at most 1e6 s and 1000 samples: 100000 s at 10 Hz')):
        ot.plan(*turn, rate=10.0, max_velocity=3e-5, max_samples=1000)
    with pytest.raises(ot.OrientationError, match=re.escape(
            'duration: duration·rate + 1 must be at most 1000 samples: 100 s × 10 Hz = 1001')):
        ot.plan(*turn, duration=100.0, rate=10.0, max_samples=1000)
    monkeypatch.undo()
    assert len(ot.plan(*turn, duration=99.9, rate=10.0, max_samples=1000)) == 1000


@pytest.mark.parametrize('method', ot.METHODS)
@pytest.mark.parametrize('limit', [5e-324, 1e-300, 1e-20])
def test_a_least_time_beyond_the_longest_duration_is_one_line(method, limit):
    """Limits so low that the least time is astronomical: one line, no overflow on the way."""
    starts = [{}] + ([{'initial_velocity': [1e-3, 0.0, 0.0]}] if method == 'spline' else [])
    for profile in ot.PROFILES:
        for start in starts if profile == 'linear' else [{}]:
            for name in LIMITS:
                with warnings.catch_warnings():
                    warnings.simplefilter('error')
                    message = refusal('rpy(0, 0, 0)', 'rpy(0.5, -1, 3)', method=method,
                                      profile=profile, duration=None, rate=1000.0,
                                      **{name: limit}, **start)
                # A start faster than max_velocity is refused as such, first.
                want = 'initial_velocity: ' if start and name == 'max_velocity' else \
                    'duration: the least time must be at most 1e6 s'
                assert message.startswith(want), message
