"""The angular jerk j = dα/dt: analytic for every method and profile, and carried by JSON."""
import json
import warnings

import numpy as np
import orient_traj as ot
from orient_traj import trajectory
import pytest
import quaternion  # numpy-quaternion: w, x, y, z order
from scipy.spatial.transform import Rotation, Slerp

METHODS = ('lin_euler', 'lin_matrix', 'lerp', 'slerp', 'squad')
PROFILES = ('linear', 'cubic', 'quintic', 'trapezoidal')
START, GOAL = 'rpy(0.1, 0.2, 0.3)', 'rpy(1, -0.5, 1.5)'
VIAS = {'direct': (), 'via': ('rpy(0.5, 0.4, -0.2)', 'euler_ZXZ(0.4, 1.0, 0.2)')}
DURATION, SAMPLES = 2.0, 4001
DT = DURATION / (SAMPLES - 1)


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


def path_share(profile, t):
    """s(t) over [0, DURATION] for every profile (trapezoidal: thirds), written out."""
    tau = np.clip(t / DURATION, 0, 1)
    if profile == 'linear':
        return tau
    if profile in ('cubic', 'quintic'):
        return smoothstep(profile, tau)[0]
    # Accelerate over T/3, cruise, decelerate over T/3: s = 9τ²/4 … 1 − 9(1 − τ)²/4.
    return np.where(tau < 1 / 3, 2.25 * tau ** 2,
                    np.where(tau > 2 / 3, 1 - 2.25 * (1 - tau) ** 2, 1.5 * tau - 0.25))


def jump_instants(profile, segments):
    """Where α may jump by design: the trapezoidal phase switches and the segment joins."""
    instants = [DURATION / 3, 2 * DURATION / 3] if profile == 'trapezoidal' else []
    fine = np.linspace(0, DURATION, 200_001)
    s = path_share(profile, fine)
    instants += [float(np.interp(k / segments, s, fine)) for k in range(1, segments)]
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
    keep = away_from(traj.t[1:-1], jump_instants(profile, len(VIAS[via]) + 1), 4 * DT)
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
    # Central differences are O(dt²), at most 5e-6 of the scale here; a wrong rate is off by
    # O(1) of it.
    assert err.max() <= 3e-5 * scale, f'{name}: max error {err.max():.3g} (scale {scale:.3g})'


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

@pytest.mark.parametrize('method', METHODS)
def test_jerk_at_a_waypoint_is_that_of_the_segment_beginning_there(method):
    """A sample on a join belongs to the next segment: its j is the right-sided derivative."""
    n = 2 * 1000 + 1
    traj = plan(START, GOAL, waypoints=[VIAS['via'][0]], method=method, profile='linear',
                samples=n, duration=DURATION)
    dt = DURATION / (n - 1)
    i = 1000
    alpha, jerk = traj.angular_acceleration, traj.angular_jerk
    forward = (-3 * alpha[i] + 4 * alpha[i + 1] - alpha[i + 2]) / (2 * dt)
    backward = (3 * alpha[i - 1] - 4 * alpha[i - 2] + alpha[i - 3]) / (2 * dt)
    scale = max(1.0, np.abs(jerk).max())
    assert np.abs(jerk[i] - forward).max() <= 1e-3 * scale
    if method != 'slerp':
        # The left side is another value: the sample really sits on a jump.
        assert np.abs(jerk[i] - backward).max() > 1e-2 * scale or \
            np.abs(alpha[i] - alpha[i - 1]).max() > 1e-2


@pytest.mark.parametrize('method', METHODS)
def test_jerk_at_a_trapezoidal_switch_is_one_sided_and_finite(method):
    """At a phase switch j is the derivative within one of the two phases, never infinite."""
    traj = plan(START, GOAL, method=method, profile='trapezoidal', samples=SAMPLES,
                duration=DURATION)
    alpha, jerk = traj.angular_acceleration, traj.angular_jerk
    assert np.isfinite(jerk).all()
    scale = max(1.0, np.abs(jerk).max())
    for t_switch in (DURATION / 3, 2 * DURATION / 3):
        for i in np.flatnonzero(np.abs(traj.t - t_switch) < 1.5 * DT):
            forward = (-3 * alpha[i] + 4 * alpha[i + 1] - alpha[i + 2]) / (2 * DT)
            backward = (3 * alpha[i] - 4 * alpha[i - 1] + alpha[i - 2]) / (2 * DT)
            sides = min(np.abs(jerk[i] - forward).max(), np.abs(jerk[i] - backward).max())
            assert sides <= 1e-3 * scale, (t_switch, i)


# --- hand-derived: slerp about a fixed axis ----------------------------------------------------

TURN = 1.2
AXIS_BODY = np.array([2.0, -1.0, 2.0]) / 3.0
START_ROT = Rotation.from_euler('ZYX', [0.4, -0.3, 0.9])


def fixed_axis_turn(profile, samples=201):
    goal = START_ROT * Rotation.from_rotvec(TURN * AXIS_BODY)
    traj = plan(START_ROT.as_quat(), goal.as_quat(), method='slerp', profile=profile,
                samples=samples, duration=DURATION)
    return traj, START_ROT.apply(AXIS_BODY)


@pytest.mark.parametrize('profile', ['cubic', 'quintic'])
def test_slerp_jerk_is_the_profiles_third_derivative_times_the_angle(profile):
    """‖j‖ = |s‴(t)|·θ about the fixed axis (parent frame): the profile, differentiated by hand."""
    traj, axis = fixed_axis_turn(profile)
    tau = traj.t / DURATION
    s, ds, dds, ddds = smoothstep(profile, tau)
    np.testing.assert_allclose(traj.angular_velocity, np.outer(ds / DURATION * TURN, axis),
                               atol=1e-12)
    np.testing.assert_allclose(traj.angular_acceleration,
                               np.outer(dds / DURATION ** 2 * TURN, axis), atol=1e-11)
    np.testing.assert_allclose(traj.angular_jerk, np.outer(ddds / DURATION ** 3 * TURN, axis),
                               atol=1e-10)
    first = 60 * TURN / DURATION ** 3 if profile == 'quintic' else -12 * TURN / DURATION ** 3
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
@pytest.mark.parametrize('profile', ['linear', 'cubic', 'quintic'])
def test_rates_match_differenced_scipy_quaternions(method, profile):
    """Differenced scipy Slerp, a normalised blend, scipy's Euler angles: the same ω, α, j."""
    traj, rotations_at = oracle_case(method, profile)
    inner = slice(1, -1)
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
                            (1.0, {'max_velocity': 1e9, 'max_acceleration': 1e9})):
        if extra and profile != 'trapezoidal':
            continue
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', UserWarning)
            warnings.simplefilter('error', RuntimeWarning)
            traj = ot.plan(START, GOAL, waypoints=[VIAS['via'][0]], method=method,
                           profile=profile, samples=50, duration=duration, **extra)
        assert np.isfinite(traj.angular_jerk).all()
        assert np.isfinite(traj.metrics['max_angular_jerk'])
        json.loads(traj.to_json(), parse_constant=_refuse)
