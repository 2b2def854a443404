"""The spline method: C² through every key, the geodesic without waypoints, a moving start."""
import math
import warnings

from hypothesis import given, settings, strategies as st
import numpy as np
import orient_traj as ot
from orient_traj import interpolate, spline, trajectory
from orient_traj.rotations.matrix import matrix_from_quaternion
import pytest
import quaternion  # numpy-quaternion: w, x, y, z order
from scipy.spatial.transform import Rotation, Slerp

PROPERTY = settings(derandomize=True, max_examples=30, deadline=None, database=None)
START_ROT = Rotation.from_euler('ZYX', [0.4, -0.3, 0.9])
RATES = ('angular_velocity', 'angular_acceleration', 'angular_jerk')
LIMITS = ('max_velocity', 'max_acceleration', 'max_jerk')
RATE_OF = dict(zip(LIMITS, RATES))


def plan(*args, **kwargs):
    """Plan with gimbal-lock warnings silenced."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UserWarning)
        return ot.plan(*args, **kwargs)


def chain(turns, start=START_ROT):
    """Keys q_0 = start, q_(k+1) = q_k ⊗ Exp(turn_k) (body-frame rotation vectors)."""
    rotation, keys = start, [start.as_quat()]
    for turn in turns:
        rotation = rotation * Rotation.from_rotvec(turn)
        keys.append(rotation.as_quat())
    return np.array(keys)


def spline_plan(keys, **kwargs):
    return plan(keys[0], keys[-1], waypoints=list(keys[1:-1]), method='spline', **kwargs)


def rotation_gap(a, b):
    """Return the angle between rotations given as xyzw quaternions (scipy), rad."""
    return (Rotation.from_quat(a).inv() * Rotation.from_quat(b)).magnitude()


def norms(x):
    return np.linalg.norm(x, axis=-1)


class Layout:
    """
    Keys whose turn angles are whole multiples of ``unit``, and a sample on each key's instant.

    With M multiples in all and N = M·per + 1 samples, key k is due at sample
    per·(m_0 + … + m_(k−1)) if segment times are in proportion to the angles.
    """

    def __init__(self, axes, multiples, unit, per, duration):
        self.turns = [m * unit * np.asarray(a) / np.linalg.norm(a)
                      for a, m in zip(axes, multiples)]
        self.keys = chain(self.turns)
        self.index = per * np.concatenate([[0], np.cumsum(multiples)])
        self.samples = int(self.index[-1]) + 1
        self.duration = duration
        # Each segment's share of the time: its angle over the total.
        self.h = duration * np.array(multiples) / sum(multiples)

    def plan(self, **kwargs):
        return spline_plan(self.keys, samples=self.samples, duration=self.duration, **kwargs)


axes = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 0.2)
layouts = st.builds(
    Layout, axes=st.lists(axes, min_size=5, max_size=5),
    multiples=st.lists(st.integers(1, 12), min_size=1, max_size=5),
    unit=st.sampled_from([1e-4, 0.02, 0.1]), per=st.sampled_from([40, 80]),
    duration=st.floats(0.5, 4.0))
vectors = st.tuples(*[st.floats(-2, 2)] * 3).map(np.array)


# --- no waypoints: the geodesic -----------------------------------------------------------------

def quintic(tau):
    """s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its first three derivatives in τ."""
    return (10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5,
            30 * tau ** 2 - 60 * tau ** 3 + 30 * tau ** 4,
            60 * tau - 180 * tau ** 2 + 120 * tau ** 3, 60 - 360 * tau + 360 * tau ** 2)


@PROPERTY
@given(axis=axes, angle=st.floats(1e-4, 3.0), duration=st.floats(0.2, 5.0))
def test_without_waypoints_the_spline_is_the_geodesic_at_rest_at_both_ends(axis, angle,
                                                                           duration):
    """One segment at rest at both ends: scipy's Slerp at the quintic s, ω along one axis."""
    keys = chain([angle * np.array(axis) / np.linalg.norm(axis)])
    traj = spline_plan(keys, samples=201, duration=duration)
    tau = traj.t / duration
    s, ds, dds, ddds = quintic(tau)
    slerp = Slerp([0.0, 1.0], Rotation.from_quat(keys))
    assert rotation_gap(traj.quaternions, slerp(s).as_quat()).max() <= 1e-12
    # Parent frame: the start's rotation applied to the body axis.
    n = START_ROT.apply(np.array(axis) / np.linalg.norm(axis))
    for name, derivative, power in zip(RATES, (ds, dds, ddds), (1, 2, 3)):
        want = np.outer(derivative * angle / duration ** power, n)
        scale = np.abs(want).max()
        np.testing.assert_allclose(getattr(traj, name), want, atol=1e-9 * scale, err_msg=name)


# --- through the keys ---------------------------------------------------------------------------

@PROPERTY
@given(layout=layouts)
def test_keys_are_on_the_path_at_times_in_proportion_to_their_angles(layout):
    traj = layout.plan()
    np.testing.assert_array_less(rotation_gap(traj.quaternions[layout.index], layout.keys),
                                 1e-12)
    assert len(traj.keys) == len(layout.keys)
    # Rest at both ends.
    scale = norms(traj.angular_velocity).max()
    for name in RATES[:2]:
        assert norms(getattr(traj, name)[[0, -1]]).max() <= 1e-12 * max(scale, 1e-300)


def continuity_gaps(traj, index):
    """
    Return how far ω and α are from their left limits at the samples ``index``, and may be.

    The left limit is the Taylor step from the sample before, ω + dt·α + dt²/2·j and
    α + dt·j, short of it by at most dt³/6 and dt²/2 of the largest dj/dt on the left;
    that is bounded by twice the largest step of j between samples, over dt, away from
    the keys (where j jumps by design). A jump of ω or α is far above it.
    """
    dt = traj.t[1] - traj.t[0]
    w, a, j = (getattr(traj, name) for name in RATES)
    steps = norms(np.diff(j, axis=0))
    steps[index - 1] = 0.0
    snap = 2 * steps.max() / dt
    gaps = (norms(w[index] - (w[index - 1] + dt * a[index - 1] + dt * dt / 2 * j[index - 1])),
            norms(a[index] - (a[index - 1] + dt * j[index - 1])))
    allowed = (dt ** 3 / 6 * snap, dt ** 2 / 2 * snap)
    return gaps, allowed


def assert_continuous(traj, index):
    dt = traj.t[1] - traj.t[0]
    for name, gap, allowed, rate in zip(RATES, *continuity_gaps(traj, index), RATES[1:]):
        floor = 1e-10 * max(norms(getattr(traj, rate)).max() * dt, 1e-300)
        assert (gap <= allowed + floor).all(), (name, gap, allowed)
    # And everywhere else: no step larger than dt·(the largest rate of the next order). The
    # steps into the keys are the ones checked above: there j jumps by design and its left
    # limit, which bounds that step, is no sample's.
    for name, rate in zip(RATES[:2], RATES[1:]):
        steps = norms(np.diff(getattr(traj, name), axis=0))
        steps[index - 1] = 0.0
        bound = dt * norms(getattr(traj, rate)).max()
        assert steps.max() <= 1.01 * bound + 1e-12 * max(bound, 1e-300), name


@PROPERTY
@given(layout=layouts)
def test_omega_and_alpha_are_continuous_through_every_key(layout):
    """C²: at each interior key ω and α equal their left limits; no step between samples."""
    traj = layout.plan()
    interior = layout.index[1:-1]
    if len(interior):
        assert_continuous(traj, interior)


def test_continuity_check_sees_the_jump_of_squad():
    """The same check at squad's waypoint, where α jumps by design, fails: it can."""
    keys = chain([[0.5, 0.2, 0.0], [0.0, 0.7, 0.3]])
    traj = plan(keys[0], keys[-1], waypoints=[keys[1]], method='squad', samples=1601,
                duration=2.0)
    gaps, allowed = continuity_gaps(traj, np.array([800]))
    assert gaps[1][0] > 100 * allowed[1]


@PROPERTY
@given(layout=layouts.filter(lambda layout: len(layout.turns) >= 2))
def test_interior_keys_move_at_the_rates_of_the_parabola_through_their_neighbours(layout):
    """
    At key k, ω_b = (h_k·v_in + h_(k−1)·v_out)/(h_(k−1) + h_k), α_b = 2(v_out − v_in)/(same).

    v are the mean rates Log(q_(k−1)*q_k)/h_(k−1) and Log(q_k*q_(k+1))/h_k; parent = R_k·body.
    """
    traj = layout.plan()
    h, mean = layout.h, [t / dt for t, dt in zip(layout.turns, layout.h)]
    for k in range(1, len(layout.turns)):
        rotation = Rotation.from_quat(layout.keys[k])
        v_in, v_out = mean[k - 1], mean[k]
        omega = (h[k] * v_in + h[k - 1] * v_out) / (h[k - 1] + h[k])
        alpha = 2 * (v_out - v_in) / (h[k - 1] + h[k])
        i = layout.index[k]
        scale = max(norms(np.array(mean)).max(), 1e-300)
        np.testing.assert_allclose(traj.angular_velocity[i], rotation.apply(omega),
                                   atol=1e-9 * scale)
        np.testing.assert_allclose(traj.angular_acceleration[i], rotation.apply(alpha),
                                   atol=1e-9 * scale / h.min())


def test_equal_turns_about_one_axis_pass_the_middle_key_at_the_mean_rate():
    """Two turns of 0.6 rad about z in 2 s: the middle key at 1 s, ω = 1.2 rad / 2 s, α = 0."""
    keys = chain([[0.0, 0.0, 0.6], [0.0, 0.0, 0.6]])
    traj = spline_plan(keys, samples=201, duration=2.0)
    z = START_ROT.apply([0.0, 0.0, 1.0])
    # The parabola through three points on a line is the line: ω = 1.2 rad / 2 s, α = 0.
    np.testing.assert_allclose(traj.angular_velocity[100], 0.6 * z, atol=1e-12)
    np.testing.assert_allclose(traj.angular_acceleration[100], 0.0, atol=1e-12)
    # A fixed axis throughout, and the angle of the middle key at the middle time.
    assert norms(np.cross(traj.angular_velocity, z)).max() <= 1e-12
    assert rotation_gap(traj.quaternions[100], keys[1]) <= 1e-12


# --- repeated keys ------------------------------------------------------------------------------

def test_repeated_keys_are_dropped():
    """A key equal to the one before (q or −q) adds no segment: the plan is that without it."""
    keys = chain([[0.3, 0.1, 0.0], [0.0, 0.5, 0.2], [0.4, 0.0, -0.3]])
    clean = spline_plan(keys, samples=301, duration=2.0)
    repeated = [keys[0], keys[0], keys[1], -keys[1], keys[1], keys[2], keys[3]]
    traj = plan(keys[0], keys[3], waypoints=repeated, method='spline', samples=301,
                duration=2.0)
    assert len(traj.keys) == 4
    np.testing.assert_array_less(rotation_gap(traj.keys, keys), 1e-12)
    for name in ('quaternions',) + RATES:
        np.testing.assert_allclose(getattr(traj, name), getattr(clean, name), atol=1e-12,
                                   err_msg=name)


@pytest.mark.parametrize('state', [{}, {'initial_velocity': [0.3, -0.2, 0.1]}])
def test_all_keys_equal(state):
    """No turn at all: at rest it stays; moving it comes back to the start and stops."""
    key = START_ROT.as_quat()
    traj = plan(key, -key, waypoints=[key, key], method='spline', samples=101, duration=2.0,
                **state)
    assert len(traj.keys) == 2
    assert rotation_gap(traj.quaternions[-1], key) <= 1e-12
    np.testing.assert_allclose(traj.angular_velocity[-1], 0.0, atol=1e-12)
    if not state:
        assert rotation_gap(traj.quaternions, key).max() <= 1e-15
        for name in RATES:
            assert np.abs(getattr(traj, name)).max() == 0.0
    else:
        np.testing.assert_allclose(traj.angular_velocity[0], state['initial_velocity'],
                                   atol=1e-12)
        assert rotation_gap(traj.quaternions, key).max() > 0.01


# --- a moving start -----------------------------------------------------------------------------

def quaternion_rates(q, dt):
    """ω and α at the first sample from one-sided 3-point differences of q (parent frame)."""
    as_q = (lambda x: quaternion.as_quat_array(np.roll(x, 1, axis=-1)))
    d1 = (-3 * q[0] + 4 * q[1] - q[2]) / (2 * dt)
    d2 = (2 * q[0] - 5 * q[1] + 4 * q[2] - q[3]) / dt ** 2
    conj = np.conjugate(as_q(q[0]))
    return (quaternion.as_float_array(2 * as_q(d1) * conj)[1:],
            quaternion.as_float_array(2 * as_q(d2) * conj)[1:])


@PROPERTY
@given(layout=layouts, velocity=vectors, acceleration=vectors.map(lambda v: 4 * v))
def test_a_moving_start_leaves_with_its_state_and_stops_at_the_goal(layout, velocity,
                                                                    acceleration):
    traj = layout.plan(initial_velocity=velocity, initial_acceleration=acceleration)
    scale = max(1.0, norms(traj.angular_velocity).max())
    np.testing.assert_allclose(traj.angular_velocity[0], velocity, atol=1e-9 * scale)
    np.testing.assert_allclose(traj.angular_acceleration[0], acceleration,
                               atol=1e-9 * max(1.0, norms(traj.angular_acceleration).max()))
    assert rotation_gap(traj.quaternions[-1], layout.keys[-1]) <= 1e-12
    assert norms(traj.angular_velocity[-1]) <= 1e-9 * scale
    assert norms(traj.angular_acceleration[-1]) <= 1e-9 * norms(traj.angular_acceleration).max()
    # Still through every key at its instant, and C² through it.
    np.testing.assert_array_less(rotation_gap(traj.quaternions[layout.index], layout.keys),
                                 1e-11)
    if len(layout.index) > 2:
        assert_continuous(traj, layout.index[1:-1])


def test_the_start_state_is_in_the_parent_frame():
    """Differenced quaternions at t = 0 give the ω and α asked for, not their body versions."""
    keys = chain([[0.4, -0.2, 0.3], [0.1, 0.6, 0.0]], start=Rotation.from_euler(
        'xyz', [1.0, 0.5, -0.7]))
    velocity, acceleration = np.array([0.0, 0.0, 1.0]), np.array([0.5, 0.0, 0.0])
    traj = spline_plan(keys, samples=200_001, duration=2.0, initial_velocity=velocity,
                       initial_acceleration=acceleration)
    omega, alpha = quaternion_rates(traj.quaternions[:4], traj.t[1])
    np.testing.assert_allclose(omega, velocity, atol=1e-6)
    np.testing.assert_allclose(alpha, acceleration, atol=1e-3)
    assert np.abs(Rotation.from_quat(keys[0]).inv().apply(velocity) - velocity).max() > 0.1


@settings(derandomize=True, max_examples=25, deadline=None, database=None)
@given(layout=layouts, velocity=vectors, acceleration=vectors,
       room=st.fixed_dictionaries({}, optional={name: st.floats(1.2, 3.0) for name in LIMITS}),
       fallback=st.floats(1.2, 3.0))
def test_least_time_from_a_moving_start_keeps_the_limits(layout, velocity, acceleration,
                                                         room, fallback):
    """
    Limits that the layout's duration keeps: the least time is at most that duration.

    The limits are that plan's peaks times some room (at least 1.2: where the peaks are not
    monotonic in the span, above their bumps). The least time is searched, not exact:
    every sample within the limits, and 3 % less (if that is 3 periods or more) breaks one.
    """
    state = {'initial_velocity': velocity, 'initial_acceleration': acceleration}
    rate = 2000.0
    free = spline_plan(layout.keys, rate=rate, duration=layout.duration, **state)
    if not room:
        room = {'max_jerk': fallback}
    limits = {name: factor * norms(getattr(free, RATE_OF[name])).max()
              for name, factor in room.items()}
    traj = spline_plan(layout.keys, rate=rate, **state, **limits)
    steps = traj.duration * rate
    assert abs(steps - round(steps)) < 1e-6 and len(traj) == round(steps) + 1
    # The search's last grid is 1.0005 fine.
    assert traj.duration <= layout.duration * (1 + 1e-3) + 1 / rate
    for name, limit in limits.items():
        assert norms(getattr(traj, RATE_OF[name])).max() <= \
            limit * (1 + trajectory.LIMIT_TOLERANCE), name
    np.testing.assert_allclose(traj.angular_velocity[0], velocity, atol=1e-9)
    np.testing.assert_allclose(traj.angular_acceleration[0], acceleration, atol=1e-9)
    assert rotation_gap(traj.quaternions[-1], layout.keys[-1]) <= 1e-12
    shorter = math.floor(traj.duration * 0.97 * rate) / rate
    if traj.duration * rate >= 100:
        with pytest.raises(ot.OrientationError, match='^max_(velocity|acceleration|jerk): '):
            spline_plan(layout.keys, rate=rate, duration=shorter, **state, **limits)


def test_least_time_from_a_fast_start_into_a_short_first_segment():
    """
    Leave at 1 rad/s into a first segment of 1/13 of the angle: the least time is found.

    A plan of 1 s keeps a jerk limit of 3 times its own peak, so the least time exists and
    is at most 1 s.
    """
    keys = chain([[0.0, 0.0, 1e-3], [0.0, 0.0, 1.2e-2]])
    state = {'initial_velocity': [0.0, 0.0, 1.0]}
    free = spline_plan(keys, rate=2000.0, duration=1.0, **state)
    limit = 3 * norms(free.angular_jerk).max()
    traj = spline_plan(keys, rate=2000.0, max_jerk=limit, **state)
    assert traj.duration <= 1.0
    assert norms(traj.angular_jerk).max() <= limit * (1 + trajectory.LIMIT_TOLERANCE)


# --- the least time of a moving start, against a brute-force search ----------------------------

ARM = {'max_velocity': 3.0, 'max_acceleration': 10.0, 'max_jerk': 50.0}


def moving_cases():
    """Seeded states and goals as a replan meets them (and two with waypoints): (keys, ω, α)."""
    rng = np.random.default_rng(23)
    cases = []
    for seed in range(4):
        goal = Rotation.random(random_state=seed).as_quat()
        keys = interpolate.shortest_path(np.array([[0.0, 0.0, 0.0, 1.0], goal]))
        omega = rng.normal(size=3)
        alpha = rng.normal(size=3)
        cases.append((keys, omega * rng.uniform(0.5, 2.5) / norms(omega),
                      alpha * rng.uniform(1.0, 6.0) / norms(alpha)))
    for turns in ([[0.3, -0.2, 0.5], [0.4, 0.6, -0.1]], [[0.1, 0.0, 0.9], [-0.5, 0.3, 0.2],
                                                         [0.2, 0.2, 0.2]]):
        cases.append((chain(turns), np.array([0.8, -0.5, 0.2]), np.array([-2.0, 1.0, 3.0])))
    return cases


def keeps_the_limits(keys, span, omega, alpha, limits=ARM):
    """Tell whether the spline over ``span`` keeps every limit on 4001 samples and its keys."""
    curve = spline.Spline(keys, span, omega, alpha)
    u = np.union1d(np.linspace(0.0, span, 4001), curve.knots)
    _, *rates = curve.sample(u)
    return all(norms(rate).max() <= limits[name] for rate, name in zip(rates, LIMITS))


@pytest.mark.parametrize('case', range(6))
def test_the_least_time_of_a_moving_start_is_within_1e_3_of_a_brute_force_search(case):
    """
    The span found keeps the limits 0.1 % longer; every span up to 0.1 % shorter breaks one.

    The spans shorter are a fine scan from the direct angle at max_velocity (a bound of any
    plan), sampled by Spline.sample densely, not by the search's own evaluation of the peaks.
    """
    keys, omega, alpha = moving_cases()[case]
    path = trajectory._Path('spline', 'linear', keys, None, None, ARM, (omega, alpha))
    least = path._moving_least()
    assert keeps_the_limits(keys, least * (1 + 1e-3), omega, alpha)
    lowest = path.least_bound()
    scan = np.geomspace(lowest, least * (1 - 1e-3), max(2, int(np.log(least / lowest) / 2e-3)))
    assert not any(keeps_the_limits(keys, span, omega, alpha) for span in scan)


def test_the_least_time_of_a_moving_start_is_on_the_rate_grid_and_kept_by_plan():
    """path.least_time rounds the search up to whole periods; plan() keeps every limit."""
    keys, omega, alpha = moving_cases()[0]
    path = trajectory._Path('spline', 'linear', keys, None, None, ARM, (omega, alpha))
    span, phases = path.least_time(1000.0)
    assert phases is None
    assert span * 1000 == round(span * 1000) and span >= path._moving_least()
    traj = plan(keys[0], keys[1], method='spline', rate=1000.0, initial_velocity=omega,
                initial_acceleration=alpha, **ARM)
    assert traj.duration == pytest.approx(span, abs=2e-3)
    for name, rate in RATE_OF.items():
        assert norms(getattr(traj, rate)).max() <= ARM[name] * (1 + trajectory.LIMIT_TOLERANCE)


# --- the span's pieces: the chart of two keys, the peaks ---------------------------------------

@pytest.mark.parametrize('angle', [0.0, 1e-9, 1e-4, 0.7, 3.1, np.pi])
def test_the_chart_of_two_keys_is_that_of_the_general_one(angle):
    """Two keys' turn, rotation and angle, in floats, are those of the array path to rounding."""
    start = Rotation.from_euler('xyz', [0.3, -1.1, 2.0])
    turn = Rotation.from_rotvec([0.6 * angle, 0.0, 0.8 * angle])
    keys = interpolate.shortest_path(np.array([start.as_quat(), (start * turn).as_quat()]))
    chart = spline.prepare(keys, np.zeros(3), np.zeros(3))
    turns, fractions = spline._turns(keys)
    np.testing.assert_allclose(chart.turns, turns, rtol=0, atol=1e-15)
    np.testing.assert_allclose(chart.rotations, matrix_from_quaternion(keys[:-1]), rtol=0,
                               atol=1e-15)
    np.testing.assert_allclose(chart.angles, norms(turns), rtol=0, atol=1e-15)
    assert chart.angles[0] == pytest.approx(angle, abs=1e-14)
    np.testing.assert_array_equal(chart.fractions, fractions)


@pytest.mark.parametrize('case', range(6))
def test_peaks_are_those_of_the_samples_and_between_them_closely(case):
    """
    On a grid, the peaks of every span are the largest norms of Spline.sample there.

    ``between``: within 1e-4 of the peaks of 20 001 samples a segment, and never below the
    grid's own.
    """
    keys, omega, alpha = moving_cases()[case]
    spans = np.array([0.7, 1.3, 2.9])
    count = 64
    grid = spline.peaks(keys, spans, omega, alpha, count)
    close = spline.peaks(keys, spans, omega, alpha, count, between=True)
    for span, top, near in zip(spans, grid, close):
        curve = spline.Spline(keys, span, omega, alpha)
        knots = curve.knots
        for samples, want, rtol in ((count, top, 1e-12), (20_001, near, 1e-4)):
            u = np.concatenate([np.linspace(a, b, samples) for a, b in zip(knots[:-1],
                                                                           knots[1:])])
            _, *rates = curve.sample(u)
            np.testing.assert_allclose(want, [norms(r).max() for r in rates], rtol=rtol)
    assert (close >= grid).all()
