"""The angular jerk j = dα/dt: analytic for every method and profile, and carried by JSON."""
import json
import math
import warnings

import numpy as np
import orient_traj as ot
from orient_traj import trajectory
import pytest
import quaternion  # numpy-quaternion: w, x, y, z order
from scipy.spatial.transform import Rotation, Slerp

METHODS = ('lin_euler', 'lin_matrix', 'lerp', 'slerp', 'squad', 'spline')
PROFILES = ('linear', 'cubic', 'quintic', 'trapezoidal', 'scurve')
START, GOAL = 'rpy(0.1, 0.2, 0.3)', 'rpy(1, -0.5, 1.5)'
VIAS = {'direct': (), 'via': ('rpy(0.5, 0.4, -0.2)', 'euler_ZXZ(0.4, 1.0, 0.2)')}
DURATION, SAMPLES = 2.0, 4001
DT = DURATION / (SAMPLES - 1)
# scurve without limits: t_a = T/3, each jerk phase t_j = T/12; its phase switches.
SCURVE_TA, SCURVE_TJ = DURATION / 3, DURATION / 12
SCURVE_SWITCHES = np.array([SCURVE_TJ, SCURVE_TA - SCURVE_TJ, SCURVE_TA,
                            DURATION - SCURVE_TA, DURATION - SCURVE_TA + SCURVE_TJ,
                            DURATION - SCURVE_TJ])


def plan(*args, **kwargs):
    """Plan with gimbal-lock warnings silenced (lin_euler may pass near a lock)."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UserWarning)
        return ot.plan(*args, **kwargs)


def smoothstep(profile, tau):
    """s(τ) of the polynomial profiles and its first three derivatives in τ, written out."""
    if profile == 'cubic':
        return (3 * tau ** 2 - 2 * tau ** 3, 6 * tau - 6 * tau ** 2, 6 - 12 * tau,
                np.full_like(tau, -12.0))
    return (10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5,
            30 * tau ** 2 - 60 * tau ** 3 + 30 * tau ** 4,
            60 * tau - 180 * tau ** 2 + 120 * tau ** 3,
            60 - 360 * tau + 360 * tau ** 2)


def seven_steps(t, side='right'):
    """
    s(t), ṡ, s̈, s‴ of scurve over [0, DURATION] without limits, as a sum of jerk steps.

    The jerk is ±J on [0, t_j], [t_a − t_j, t_a] and the mirrored phases: a step c_i at
    t_i adds c_i·J·(t − t_i)₊³/6 to s, J such that s(T) = 1. ``side``: the jerk at a
    switch is that after it (``right``) or before it (``left``).
    """
    steps = [(0.0, 1), (SCURVE_TJ, -1), (SCURVE_TA - SCURVE_TJ, -1), (SCURVE_TA, 1),
             (DURATION - SCURVE_TA, -1), (DURATION - SCURVE_TA + SCURVE_TJ, 1),
             (DURATION - SCURVE_TJ, 1)]

    def powers(x, k):
        if k == 0:
            return sum(c * ((x >= at) if side == 'right' else (x > at)) for at, c in steps)
        return sum(c * np.maximum(x - at, 0.0) ** k / math.factorial(k) for at, c in steps)
    jerk = 1 / powers(np.array(DURATION), 3)
    return tuple(jerk * powers(np.asarray(t, dtype=float), k) for k in (3, 2, 1, 0))


def path_share(profile, t):
    """s(t) over [0, DURATION] for every profile (trapezoidal: thirds), written out."""
    tau = np.clip(t / DURATION, 0, 1)
    if profile == 'linear':
        return tau
    if profile in ('cubic', 'quintic'):
        return smoothstep(profile, tau)[0]
    if profile == 'scurve':
        return seven_steps(np.clip(t, 0, DURATION))[0]
    # Accelerate over T/3, cruise, decelerate over T/3: s = 9τ²/4 … 1 − 9(1 − τ)²/4.
    return np.where(tau < 1 / 3, 2.25 * tau ** 2,
                    np.where(tau > 2 / 3, 1 - 2.25 * (1 - tau) ** 2, 1.5 * tau - 0.25))


def join_shares(method, keys):
    """
    Return the path parameter s at each interior key.

    It is k/K, or for spline the share of the total turn angle up to the key (scipy's).
    """
    count = len(keys) - 1
    if method != 'spline':
        return np.arange(1, count) / count
    rotations = Rotation.from_quat([ot.parse_orientation(k) for k in keys])
    angles = (rotations[:-1].inv() * rotations[1:]).magnitude()
    return np.cumsum(angles)[:-1] / angles.sum()


def jump_instants(profile, joins):
    """
    Return where α or j may jump by design.

    The phase switches of trapezoidal (α) and scurve (j), and the segment joins at the path
    parameters ``joins`` (α, or j for spline).
    """
    instants = [DURATION / 3, 2 * DURATION / 3] if profile == 'trapezoidal' else []
    if profile == 'scurve':
        instants += list(SCURVE_SWITCHES)
    fine = np.linspace(0, DURATION, 200_001)
    s = path_share(profile, fine)
    instants += [float(np.interp(share, s, fine)) for share in joins]
    return np.array(instants)


def away_from(t, instants, margin):
    """Mask the samples farther than ``margin`` from every instant."""
    if len(instants) == 0:
        return np.ones(len(t), dtype=bool)
    return np.abs(t[:, None] - instants[None, :]).min(axis=1) > margin


def numerical_omega(q, dt):
    """ω = 2·q̇·q* (parent frame) by central differences, for samples 1..N-2."""
    qn = quaternion.as_quat_array(np.roll(q, 1, axis=1))
    dq = quaternion.as_quat_array(np.roll((q[2:] - q[:-2]) / (2 * dt), 1, axis=1))
    return quaternion.as_float_array(2 * dq * np.conjugate(qn[1:-1]))[:, 1:]


def central(values, dt):
    return (values[2:] - values[:-2]) / (2 * dt)


# --- every method × profile against finite differences -----------------------------------------

@pytest.fixture(scope='module', params=[(m, p, v) for m in METHODS for p in PROFILES
                                        for v in VIAS])
def fine(request):
    method, profile, via = request.param
    traj = plan(START, GOAL, waypoints=list(VIAS[via]), method=method, profile=profile,
                samples=SAMPLES, duration=DURATION)
    assert np.allclose(np.diff(traj.t), DT, rtol=1e-9)
    joins = join_shares(method, (START,) + VIAS[via] + (GOAL,))
    keep = away_from(traj.t[1:-1], jump_instants(profile, joins), 4 * DT)
    return traj, keep, VIAS[via]


@pytest.mark.parametrize('name', ['angular_velocity', 'angular_acceleration', 'angular_jerk'])
def test_each_rate_is_the_derivative_of_the_one_before(fine, name):
    """ω from the quaternions, α from ω and j from α, central differences, away from jumps."""
    traj, keep, _ = fine
    values = getattr(traj, name)
    assert values.shape == (SAMPLES, 3) and np.isfinite(values).all()
    if name == 'angular_velocity':
        want = numerical_omega(traj.quaternions, DT)
    else:
        before = 'angular_velocity' if name == 'angular_acceleration' else 'angular_acceleration'
        want = central(getattr(traj, before), DT)
    scale = max(1.0, np.abs(want[keep]).max())
    err = np.abs(values[1:-1] - want).max(axis=1)[keep]
    # Central differences are O(dt²): dt²/6 of the third derivative of what is differenced,
    # at most 5e-6 of the scale here, but for spline near its keys, where that derivative
    # (dj/dt for α, d²j/dt² for j, from differences of the analytic j) grows; a wrong rate
    # is off by O(1) of the scale.
    jerk = traj.angular_jerk
    if name == 'angular_velocity':
        third = np.zeros(len(err))
    elif name == 'angular_acceleration':
        third = np.abs(central(jerk, DT)).max(axis=1)[keep]
    else:
        third = np.abs(jerk[2:] - 2 * jerk[1:-1] + jerk[:-2]).max(axis=1)[keep] / DT ** 2
    allowed = 3e-5 * scale + 2 * DT ** 2 / 6 * third
    worst = np.argmax(err - allowed)
    assert (err <= allowed).all(), \
        f'{name}: error {err[worst]:.3g} > {allowed[worst]:.3g} (scale {scale:.3g})'


def test_jerk_is_analytic_not_differenced(fine):
    """The jerk is a function of t alone: 5 coarse samples carry the fine plan's values."""
    traj, _, via = fine
    coarse = plan(START, GOAL, waypoints=list(via), method=traj.method, profile=traj.profile,
                  samples=5, duration=DURATION)
    idx = np.arange(5) * (SAMPLES - 1) // 4
    np.testing.assert_allclose(coarse.angular_jerk, traj.angular_jerk[idx],
                               atol=1e-9 * max(1.0, np.abs(traj.angular_jerk).max()))


def test_metric_is_the_largest_norm(fine):
    traj, _, _ = fine
    assert traj.metrics['max_angular_jerk'] == \
        pytest.approx(np.linalg.norm(traj.angular_jerk, axis=1).max(), rel=1e-12)


# --- what is reported where α jumps ------------------------------------------------------------

def join_case(method):
    """
    Return start, one waypoint and goal whose join is at the middle of the time.

    For spline (which times the segments by their angles) two turns of one angle, else the
    waypoint of VIAS.
    """
    if method != 'spline':
        return START, VIAS['via'][0], GOAL
    first = START_ROT * Rotation.from_rotvec([0.5, 0.2, 0.0])
    # |(0, 0.2, 0.5)| = |(0.5, 0.2, 0)|, about another axis.
    return START_ROT.as_quat(), first.as_quat(), (first * Rotation.from_rotvec(
        [0.0, 0.2, 0.5])).as_quat()


@pytest.mark.parametrize('method', METHODS)
def test_jerk_at_a_waypoint_is_that_of_the_segment_beginning_there(method):
    """A sample on a join belongs to the next segment: its j is the right-sided derivative."""
    n = 2 * 1000 + 1
    start, via, goal = join_case(method)
    traj = plan(start, goal, waypoints=[via], method=method, profile='linear',
                samples=n, duration=DURATION)
    dt = DURATION / (n - 1)
    i = 1000
    # The waypoint is the middle sample.
    key = traj.keys[1]
    assert min(np.abs(traj.quaternions[i] - key).max(),
               np.abs(traj.quaternions[i] + key).max()) <= 1e-12
    alpha, jerk = traj.angular_acceleration, traj.angular_jerk
    forward = (-3 * alpha[i] + 4 * alpha[i + 1] - alpha[i + 2]) / (2 * dt)
    backward = (3 * alpha[i - 1] - 4 * alpha[i - 2] + alpha[i - 3]) / (2 * dt)
    scale = max(1.0, np.abs(jerk).max())
    assert np.abs(jerk[i] - forward).max() <= 1e-3 * scale
    if method == 'spline':
        # C²: α is continuous at the key (its left limit by a Taylor step), j jumps.
        left = alpha[i - 1] + dt * jerk[i - 1]
        assert np.abs(alpha[i] - left).max() <= 1e-4 * np.abs(alpha).max()
        assert np.abs(jerk[i] - backward).max() > 1e-2 * scale
    elif method != 'slerp':
        # The left side is another value: the sample really sits on a jump.
        assert np.abs(jerk[i] - backward).max() > 1e-2 * scale or \
            np.abs(alpha[i] - alpha[i - 1]).max() > 1e-2


SWITCHES = {'trapezoidal': (DURATION / 3, 2 * DURATION / 3), 'scurve': tuple(SCURVE_SWITCHES)}


@pytest.mark.parametrize('method', METHODS)
@pytest.mark.parametrize('profile', sorted(SWITCHES))
def test_jerk_at_a_phase_switch_is_one_sided_and_finite(method, profile):
    """At a phase switch (α jumps, or j) j is the derivative within one of the two phases."""
    traj = plan(START, GOAL, method=method, profile=profile, samples=SAMPLES,
                duration=DURATION)
    alpha, jerk = traj.angular_acceleration, traj.angular_jerk
    assert np.isfinite(jerk).all()
    scale = max(1.0, np.abs(jerk).max())
    for t_switch in SWITCHES[profile]:
        for i in np.flatnonzero(np.abs(traj.t - t_switch) < 1.5 * DT):
            forward = (-3 * alpha[i] + 4 * alpha[i + 1] - alpha[i + 2]) / (2 * DT)
            backward = (3 * alpha[i] - 4 * alpha[i - 1] + alpha[i - 2]) / (2 * DT)
            sides = min(np.abs(jerk[i] - forward).max(), np.abs(jerk[i] - backward).max())
            assert sides <= 1e-3 * scale, (t_switch, i)


# --- hand-derived: slerp about a fixed axis ----------------------------------------------------

TURN = 1.2
AXIS_BODY = np.array([2.0, -1.0, 2.0]) / 3.0
START_ROT = Rotation.from_euler('ZYX', [0.4, -0.3, 0.9])


def fixed_axis_turn(profile, samples=241):
    goal = START_ROT * Rotation.from_rotvec(TURN * AXIS_BODY)
    traj = plan(START_ROT.as_quat(), goal.as_quat(), method='slerp', profile=profile,
                samples=samples, duration=DURATION)
    return traj, START_ROT.apply(AXIS_BODY)


def profile_rates(profile, t, side='right'):
    """ṡ, s̈, s‴ in real time of cubic, quintic and scurve (no limits), written out."""
    if profile == 'scurve':
        return seven_steps(t, side)[1:]
    _, ds, dds, ddds = smoothstep(profile, t / DURATION)
    return ds / DURATION, dds / DURATION ** 2, ddds / DURATION ** 3


@pytest.mark.parametrize('profile', ['cubic', 'quintic', 'scurve'])
def test_slerp_jerk_is_the_profiles_third_derivative_times_the_angle(profile):
    """‖j‖ = |s‴(t)|·θ about the fixed axis (parent frame): the profile, differentiated by hand."""
    traj, axis = fixed_axis_turn(profile)
    ds, dds, ddds = profile_rates(profile, traj.t)
    np.testing.assert_allclose(traj.angular_velocity, np.outer(ds * TURN, axis), atol=1e-12)
    np.testing.assert_allclose(traj.angular_acceleration, np.outer(dds * TURN, axis),
                               atol=1e-11)
    # dt = 1/120 puts a sample on each scurve switch (T/12, ...), where s‴ jumps: there the
    # jerk is that of the phase after the switch or of the one before.
    left = np.outer(profile_rates(profile, traj.t, 'left')[2] * TURN, axis)
    right = np.outer(ddds * TURN, axis)
    gap = np.minimum(np.abs(traj.angular_jerk - left).max(axis=1),
                     np.abs(traj.angular_jerk - right).max(axis=1))
    assert gap.max() <= 1e-10
    if profile == 'scurve':
        on_switch = np.abs(traj.t[:, None] - SCURVE_SWITCHES).min(axis=1) < 1e-9
        assert on_switch.sum() == 6
        np.testing.assert_allclose(traj.angular_jerk[~on_switch], right[~on_switch], atol=1e-10)
    else:
        np.testing.assert_allclose(traj.angular_jerk, right, atol=1e-10)
    first = {'quintic': 60, 'cubic': -12, 'scurve': 72}[profile] * TURN / DURATION ** 3
    np.testing.assert_allclose(traj.angular_jerk[0], first * axis, rtol=1e-12)
    np.testing.assert_allclose(traj.angular_jerk[-1], first * axis, rtol=1e-12)
    assert traj.metrics['max_angular_jerk'] == pytest.approx(abs(first), rel=1e-12)


@pytest.mark.parametrize('profile', ['linear', 'trapezoidal'])
def test_slerp_jerk_vanishes_where_s_is_piecewise_quadratic(profile):
    """s‴ = 0 in every phase, so j = 0 everywhere, the phase switches included."""
    traj, _ = fixed_axis_turn(profile)
    assert np.abs(traj.angular_jerk).max() == 0.0
    assert traj.metrics['max_angular_jerk'] == 0.0


# --- independent oracles: derivatives of other libraries' quaternions --------------------------

def stencil_rates(rotations_at, t, delta=2e-3):
    """
    ω, α and j of q(t) from 5-point differences of the quaternions ``rotations_at`` gives.

    j = 2·vec(q⃛ q* + q̈ q̇*), α = 2·vec(q̈ q*), ω = 2·vec(q̇ q*), for xyzw quaternions.
    """
    q = [rotations_at(t + k * delta) for k in range(-2, 3)]
    # Each neighbour on the centre's side (q and −q are one rotation).
    q = [x * np.sign(np.einsum('ij,ij->i', x, q[2]))[:, None] for x in q]
    d1 = (q[0] - 8 * q[1] + 8 * q[3] - q[4]) / (12 * delta)
    d2 = (-q[0] + 16 * q[1] - 30 * q[2] + 16 * q[3] - q[4]) / (12 * delta ** 2)
    d3 = (-q[0] + 2 * q[1] - 2 * q[3] + q[4]) / (2 * delta ** 3)
    as_q = (lambda x: quaternion.as_quat_array(np.roll(x, 1, axis=1)))
    conj = np.conjugate(as_q(q[2]))

    def vec(x):
        return quaternion.as_float_array(x)[:, 1:]
    return (vec(2 * as_q(d1) * conj), vec(2 * as_q(d2) * conj),
            vec(2 * (as_q(d3) * conj + as_q(d2) * np.conjugate(as_q(d1)))))


def oracle_case(method, profile):
    """Our plan on 41 samples, and q(t) from scipy for the same motion."""
    start, goal = Rotation.from_quat(ot.parse_orientation(START)), \
        Rotation.from_quat(ot.parse_orientation(GOAL))
    traj = plan(START, GOAL, method=method, profile=profile, samples=41, duration=DURATION,
                euler_seq='xyz')
    if method == 'slerp':
        slerp = Slerp([0.0, 1.0], Rotation.concatenate([start, goal]))

        def rotations_at(t):
            return slerp(path_share(profile, t)).as_quat()
    elif method == 'lerp':
        q0, q1 = start.as_quat(), goal.as_quat()
        q1 = q1 * np.sign(q0 @ q1)

        def rotations_at(t):
            s = path_share(profile, t)[:, None]
            blend = (1 - s) * q0 + s * q1
            return blend / np.linalg.norm(blend, axis=1)[:, None]
    else:
        a0, a1 = (np.array([0.1, 0.2, 0.3]), np.array([1.0, -0.5, 1.5]))

        def rotations_at(t):
            s = path_share(profile, t)[:, None]
            return Rotation.from_euler('xyz', (1 - s) * a0 + s * a1).as_quat()
    return traj, rotations_at


@pytest.mark.parametrize('method', ['slerp', 'lerp', 'lin_euler'])
@pytest.mark.parametrize('profile', ['linear', 'cubic', 'quintic', 'scurve'])
def test_rates_match_differenced_scipy_quaternions(method, profile):
    """Differenced scipy Slerp, a normalised blend, scipy's Euler angles: the same ω, α, j."""
    traj, rotations_at = oracle_case(method, profile)
    # The 5-point stencils (±4 ms) away from where the scurve's jerk jumps.
    inner = np.flatnonzero(away_from(traj.t, jump_instants(profile, []), 5e-3))[1:-1]
    want = stencil_rates(rotations_at, traj.t[inner])
    for name, value in zip(('angular_velocity', 'angular_acceleration', 'angular_jerk'), want):
        got = getattr(traj, name)[inner]
        scale = max(1.0, np.abs(value).max())
        assert np.abs(got - value).max() <= 1e-4 * scale, (name, np.abs(got - value).max())


# --- output ------------------------------------------------------------------------------------

def _refuse(constant):
    raise ValueError(f'not strict JSON: {constant}')


def test_json_carries_the_jerk_and_csv_keeps_its_columns():
    traj = plan(START, GOAL, waypoints=list(VIAS['via']), method='squad', profile='quintic',
                samples=61)
    record = json.loads(traj.to_json(), parse_constant=_refuse)
    np.testing.assert_array_equal(np.array(record['angular_jerk']), traj.angular_jerk)
    assert record['metrics']['max_angular_jerk'] == traj.metrics['max_angular_jerk']
    header, *rows = traj.to_csv().splitlines()
    assert header == 't,qx,qy,qz,qw,wx,wy,wz,speed' == ','.join(trajectory.CSV_COLUMNS)
    assert all(len(row.split(',')) == 9 for row in rows)


@pytest.mark.parametrize('method', METHODS)
@pytest.mark.parametrize('profile', PROFILES)
def test_jerk_stays_finite_at_extreme_durations(method, profile):
    """The shortest and longest durations (j ~ θ/T³ up to 1e18) give finite, strict JSON."""
    for duration, extra in ((trajectory.MIN_DURATION, {}), (trajectory.MAX_DURATION, {}),
                            (1.0, {'max_velocity': 1e9, 'max_acceleration': 1e9}),
                            (1.0, {'max_velocity': 1e9, 'max_acceleration': 1e9,
                                   'max_jerk': 1e9})):
        if extra and profile not in ('trapezoidal', 'scurve'):
            continue
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', UserWarning)
            warnings.simplefilter('error', RuntimeWarning)
            traj = ot.plan(START, GOAL, waypoints=[VIAS['via'][0]], method=method,
                           profile=profile, samples=50, duration=duration, **extra)
        assert np.isfinite(traj.angular_jerk).all()
        assert np.isfinite(traj.metrics['max_angular_jerk'])
        json.loads(traj.to_json(), parse_constant=_refuse)
