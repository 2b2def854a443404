"""The five interpolation methods, each against an independent oracle."""
import warnings

import numpy as np
import orient_traj as ot
import pytest
import quaternion  # numpy-quaternion: w, x, y, z order
from scipy.spatial.transform import Rotation, Slerp

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def to_wxyz(q):
    """Return numpy-quaternion quaternions from xyzw rows."""
    return quaternion.as_quat_array(np.roll(np.asarray(q, dtype=float), 1, axis=-1))


def to_xyzw(q):
    """Return xyzw rows from numpy-quaternion quaternions."""
    return np.roll(quaternion.as_float_array(q), -1, axis=-1)


def assert_same_rotations(got, want, atol=1e-10):
    """Assert rows of xyzw quaternions are the same rotations (q ~ -q)."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, (got.shape, want.shape)
    dist = np.minimum(np.linalg.norm(got - want, axis=-1), np.linalg.norm(got + want, axis=-1))
    i = int(np.argmax(dist))
    assert dist[i] <= atol, f'sample {i}: got {got[i]}, want {want[i]} (distance {dist[i]:.3g})'


def angle_between(a, b):
    """Return rotation angles between xyzw quaternion rows a and b (accurate near 0)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    minus, plus = np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1)
    return 4 * np.arctan2(np.minimum(minus, plus), np.maximum(minus, plus))


def continuous(qs):
    """Return the quaternions with signs chosen so consecutive ones have dot >= 0."""
    qs = np.array(qs, dtype=float)
    for i in range(1, len(qs)):
        if qs[i] @ qs[i - 1] < 0:
            qs[i] = -qs[i]
    return qs


def random_quats(seed, n):
    """Return n seeded random unit quaternions, xyzw, with random signs."""
    rng = np.random.default_rng(seed)
    q = Rotation.random(n, random_state=rng).as_quat()
    return q * rng.choice([-1.0, 1.0], size=(n, 1))


def path_parameter(traj):
    """Return the path parameter of a linear-profile trajectory: t / T."""
    return traj.t / traj.t[-1]


def plan(*args, **kwargs):
    """Plan with gimbal-lock warnings silenced (lin_euler may pass near a lock)."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UserWarning)
        return ot.plan(*args, **kwargs)


# --- slerp -------------------------------------------------------------------------------------

@pytest.mark.parametrize('seed', range(10))
def test_slerp_matches_scipy_and_numpy_quaternion(seed):
    q0, q1 = random_quats(seed, 2)
    traj = plan(q0, q1, method='slerp', samples=101)
    assert traj.quaternions.shape == (101, 4)
    u = path_parameter(traj)
    assert np.allclose(u, np.linspace(0, 1, 101), atol=1e-15)
    want = Slerp([0, 1], Rotation.from_quat([q0, q1]))(u).as_quat()
    assert_same_rotations(traj.quaternions, want, atol=1e-10)
    # numpy-quaternion's slerp does not choose the short way: hand it the near sign.
    b = q1 if q0 @ q1 >= 0 else -q1
    nq = np.slerp_vectorized(to_wxyz(q0), to_wxyz(b), u)
    assert_same_rotations(traj.quaternions, to_xyzw(nq), atol=1e-10)


def test_slerp_constant_angular_step():
    q0, q1 = random_quats(99, 2)
    traj = plan(q0, q1, method='slerp', samples=200)
    steps = angle_between(traj.quaternions[1:], traj.quaternions[:-1])
    assert np.allclose(steps, steps.mean(), rtol=1e-9, atol=0)
    assert np.isclose(steps.sum(), angle_between(q0, q1), rtol=1e-9)


# --- lerp --------------------------------------------------------------------------------------

@pytest.mark.parametrize('seed', range(5))
def test_lerp_is_the_normalized_secant(seed):
    q0, q1 = random_quats(100 + seed, 2)
    traj = plan(q0, q1, method='lerp', samples=51)
    h = path_parameter(traj)[:, None]
    b = q1 if q0 @ q1 >= 0 else -q1
    raw = (1 - h) * q0 + h * b
    assert_same_rotations(traj.quaternions, raw / np.linalg.norm(raw, axis=1)[:, None])


# --- squad -------------------------------------------------------------------------------------

def squad_oracle(points, u):
    """
    Evaluate the paper's squad through waypoints at path parameters u, equal segment shares.

    s_i = q_i exp(-(log(q_i^-1 q_i+1) + log(q_i^-1 q_i-1)) / 4), s_0 = q_0, s_N = q_N;
    squad = slerp(slerp(q_i, q_i+1, h), slerp(s_i, s_i+1, h), 2h(1 - h)).
    """
    q = to_wxyz(continuous(points))
    n_seg = len(q) - 1
    s = q.copy()
    for i in range(1, n_seg):
        inv = q[i].inverse()
        s[i] = q[i] * np.exp(-(np.log(inv * q[i + 1]) + np.log(inv * q[i - 1])) / 4)
    out = []
    for x in u:
        i = min(int(np.floor(x * n_seg)), n_seg - 1)
        h = x * n_seg - i
        a = quaternion.slerp_evaluate(q[i], q[i + 1], h)
        b = quaternion.slerp_evaluate(s[i], s[i + 1], h)
        # Both conventions (short way or not) agree only when a and b are close: check it.
        assert (quaternion.as_float_array(a) @ quaternion.as_float_array(b)) > 0
        out.append(quaternion.slerp_evaluate(a, b, 2 * h * (1 - h)))
    return to_xyzw(np.array(out))


def spread_waypoints(seed, n, step=1.2):
    """Return n waypoints, each a random rotation of at most `step` rad from the previous."""
    rng = np.random.default_rng(seed)
    rot = [Rotation.random(random_state=rng)]
    for _ in range(n - 1):
        axis = rng.normal(size=3)
        rot.append(Rotation.from_rotvec(axis / np.linalg.norm(axis) * rng.uniform(0.3, step))
                   * rot[-1])
    q = np.array([r.as_quat() for r in rot])
    return q * rng.choice([-1.0, 1.0], size=(n, 1))


@pytest.mark.parametrize('seed,n_points', [(1, 3), (2, 4), (3, 6)])
def test_squad_matches_the_papers_formula(seed, n_points):
    points = spread_waypoints(seed, n_points)
    k = 20
    n_seg = n_points - 1
    traj = plan(points[0], points[-1], waypoints=list(points[1:-1]), method='squad',
                samples=k * n_seg + 1)
    u = path_parameter(traj)
    assert_same_rotations(traj.quaternions, squad_oracle(points, u), atol=1e-9)
    # Every waypoint is exactly a sample.
    for i in range(n_points):
        assert_same_rotations(traj.quaternions[k * i][None], points[i][None], atol=1e-12)


def test_squad_with_text_waypoints():
    texts = ['rpy(0, 0, 0)', 'rpy_deg(30, 0, 0)', 'euler_WUW(0, 1, 0.5)', 'axis_angle(0, 1, 1, 2)']
    points = np.array([ot.parse_orientation(t) for t in texts])
    traj = plan(texts[0], texts[-1], waypoints=texts[1:-1], method='squad', samples=31)
    assert_same_rotations(traj.quaternions, squad_oracle(points, path_parameter(traj)),
                          atol=1e-9)


def test_squad_without_waypoints_is_slerp():
    # With s_0 = q_0 and s_1 = q_1 both inner slerps run the same arc.
    q0, q1 = random_quats(7, 2)
    traj = plan(q0, q1, method='squad', samples=41)
    want = Slerp([0, 1], Rotation.from_quat([q0, q1]))(path_parameter(traj)).as_quat()
    assert_same_rotations(traj.quaternions, want, atol=1e-10)


@pytest.mark.parametrize('method', ['slerp', 'lerp', 'lin_euler', 'lin_matrix'])
def test_piecewise_methods_hit_every_waypoint(method):
    points = spread_waypoints(11, 4)
    k = 10
    traj = plan(points[0], points[-1], waypoints=list(points[1:-1]), method=method,
                samples=3 * k + 1)
    for i in range(4):
        assert_same_rotations(traj.quaternions[k * i][None], points[i][None], atol=1e-9)


def test_piecewise_slerp_is_slerp_per_segment():
    points = spread_waypoints(12, 3)
    traj = plan(points[0], points[-1], waypoints=[points[1]], method='slerp', samples=41)
    u = path_parameter(traj)
    want = np.empty((41, 4))
    for seg in range(2):
        sel = (u >= seg / 2) & (u <= (seg + 1) / 2)
        want[sel] = Slerp([seg / 2, (seg + 1) / 2],
                          Rotation.from_quat(points[seg:seg + 2]))(u[sel]).as_quat()
    assert_same_rotations(traj.quaternions, want, atol=1e-10)


# --- lin_euler ---------------------------------------------------------------------------------

@pytest.mark.parametrize('seq,start,goal', [
    ('ZXZ', (0.1, 0.2, 7.0), (-0.5, 2.0, -4.0)),
    ('ZXZ', (0.0, 0.0, 0.0), (0.0, 2.3562, -np.pi / 2)),
    ('xyz', (0.0, 0.0, 0.0), (np.pi, 0.7853981633974483, 1.5707963267948966)),
    ('xyz', (-3.0, 1.0, 5.0), (3.0, -1.0, -5.0)),
    ('YZY', (1.0, 0.5, 0.0), (-1.0, 2.5, 3.0)),
])
def test_lin_euler_interpolates_the_angles_as_written(seq, start, goal):
    kind = 'rpy' if seq == 'xyz' else 'euler_' + seq
    fmt = f'{kind}({{}}, {{}}, {{}})'
    traj = plan(fmt.format(*map(repr, start)), fmt.format(*map(repr, goal)),
                method='lin_euler', samples=25)
    h = path_parameter(traj)[:, None]
    angles = (1 - h) * np.array(start) + h * np.array(goal)
    assert_same_rotations(traj.quaternions, Rotation.from_euler(seq, angles).as_quat())


def test_lin_euler_as_written_in_wuw_and_degrees():
    traj = plan('euler_WUW_deg(0, 0, 0)', 'euler_WUW_deg(0, 135, -90)', method='lin_euler',
                samples=50)
    h = path_parameter(traj)[:, None]
    want = Rotation.from_euler('ZXZ', h * np.array([0, 135, -90]), degrees=True).as_quat()
    assert_same_rotations(traj.quaternions, want)


def test_lin_euler_in_a_chosen_sequence_uses_scipy_angles():
    q0, q1 = random_quats(21, 2)
    traj = plan(q0, q1, method='lin_euler', euler_seq='ZYX', samples=30)
    a0, a1 = Rotation.from_quat([q0, q1]).as_euler('ZYX')
    h = path_parameter(traj)[:, None]
    assert_same_rotations(traj.quaternions, Rotation.from_euler('ZYX', (1 - h) * a0 + h * a1)
                          .as_quat())


def test_lin_euler_default_sequence_is_rpy_for_quaternions():
    q0, q1 = random_quats(22, 2)
    traj = plan(q0, q1, method='lin_euler', samples=30)
    a0, a1 = Rotation.from_quat([q0, q1]).as_euler('xyz')
    h = path_parameter(traj)[:, None]
    assert_same_rotations(traj.quaternions, Rotation.from_euler('xyz', (1 - h) * a0 + h * a1)
                          .as_quat())


def test_lin_euler_with_waypoints_is_piecewise_as_written():
    texts = ['euler_ZXZ(0, 0, 0)', 'euler_ZXZ(1, 0.5, -1)', 'euler_ZXZ(2, 1.5, 4)']
    traj = plan(texts[0], texts[2], waypoints=[texts[1]], method='lin_euler', samples=21)
    written = np.array([[0, 0, 0], [1, 0.5, -1], [2, 1.5, 4]], dtype=float)
    u = path_parameter(traj)
    seg = np.minimum((u * 2).astype(int), 1)
    h = (u * 2 - seg)[:, None]
    angles = (1 - h) * written[seg] + h * written[seg + 1]
    assert_same_rotations(traj.quaternions, Rotation.from_euler('ZXZ', angles).as_quat())


# --- lin_matrix --------------------------------------------------------------------------------

def polar(m):
    """Return the nearest rotations to the matrices m (SVD polar factor)."""
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    assert np.all(np.linalg.det(r) > 0)
    return r


@pytest.mark.parametrize('seed', range(4))
def test_lin_matrix_publishes_the_nearest_rotation_of_the_blend(seed):
    q0, q1 = random_quats(30 + seed, 2)
    if angle_between(q0, q1) > 2.8:
        q1 = Rotation.from_rotvec(Rotation.from_quat(q1).as_rotvec() * 0.5).as_quat()
    traj = plan(q0, q1, method='lin_matrix', samples=41)
    h = path_parameter(traj)[:, None, None]
    m0, m1 = Rotation.from_quat([q0, q1]).as_matrix()
    blend = (1 - h) * m0 + h * m1
    assert_same_rotations(traj.quaternions, Rotation.from_matrix(polar(blend)).as_quat(),
                          atol=1e-9)
    defects_gram = np.linalg.norm(np.swapaxes(blend, 1, 2) @ blend - np.eye(3), axis=(1, 2))
    defects_dist = np.linalg.norm(blend - polar(blend), axis=(1, 2))
    reported = traj.metrics['orthonormality_defect']
    assert (np.isclose(reported, defects_gram.max(), rtol=1e-6)
            or np.isclose(reported, defects_dist.max(), rtol=1e-6)), (
        reported, defects_gram.max(), defects_dist.max())


def test_lin_matrix_reports_per_sample_defect_and_determinant():
    goal = 'euler_WUW(0, 2.3562, -pi/2)'
    traj = plan('rpy(0, 0, 0)', goal, method='lin_matrix', samples=50)
    h = path_parameter(traj)[:, None, None]
    m1 = Rotation.from_quat(ot.parse_orientation(goal)).as_matrix()
    blend = (1 - h) * np.eye(3) + h * m1
    dets = np.linalg.det(blend)
    gram = np.linalg.norm(np.swapaxes(blend, 1, 2) @ blend - np.eye(3), axis=(1, 2))
    dist = np.linalg.norm(blend - polar(blend), axis=(1, 2))
    # Per sample, as the Trajectory's matrix_det and matrix_defect (its docstring).
    got_det = np.asarray(traj.matrix_det, dtype=float)
    got_defect = np.asarray(traj.matrix_defect, dtype=float)
    assert got_det.shape == (50,) and got_defect.shape == (50,)
    assert np.allclose(got_det, dets, atol=1e-12)
    assert np.allclose(got_defect, gram, atol=1e-12) or np.allclose(got_defect, dist, atol=1e-12)
    # The paper's "collapse", measured: the middle matrices shrink.
    assert dets.min() < 0.1 and got_det[0] == pytest.approx(1) and got_det[-1] == pytest.approx(1)


def test_other_methods_report_zero_orthonormality_defect():
    for method in ('slerp', 'lerp', 'lin_euler', 'squad'):
        traj = plan('rpy(0, 0, 0)', 'rpy(1, 0.5, 0.2)', method=method, samples=10)
        assert traj.metrics['orthonormality_defect'] == 0.0


# --- shortest path, sign continuity, degenerate cases -------------------------------------------

@pytest.mark.parametrize('method', ['slerp', 'lerp', 'squad'])
def test_shortest_way_round(method):
    # The goal written in the far hemisphere is the same 60 degree turn: go the short way.
    goal = -np.array([0.0, 0.0, np.sin(np.pi / 6), np.cos(np.pi / 6)])
    traj = plan(IDENTITY, goal, method=method, samples=61)
    from_start = angle_between(traj.quaternions, IDENTITY[None])
    assert from_start.max() <= np.pi / 3 + 1e-9
    assert traj.metrics['path_angle'] == pytest.approx(np.pi / 3, rel=1e-9)
    assert np.all(np.diff(from_start) > 0)


METHODS = ('lin_euler', 'lin_matrix', 'lerp', 'slerp', 'squad')


def test_methods_tuple():
    assert tuple(ot.METHODS)[:5] == METHODS


@pytest.mark.parametrize('method', METHODS)
def test_no_sign_flips_between_samples(method):
    for seed in range(6):
        points = random_quats(40 + seed, 4)
        traj = plan(points[0], points[-1], waypoints=list(points[1:-1]), method=method,
                    samples=61)
        q = traj.quaternions
        assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0), (method, seed)
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)


def assert_all_finite(traj):
    """Assert no NaN/inf anywhere in a trajectory's arrays and metrics."""
    for name in ('t', 'quaternions', 'angular_velocity', 'angular_acceleration', 'angular_jerk',
                 'speed'):
        assert np.all(np.isfinite(getattr(traj, name))), name
    for key, value in traj.metrics.items():
        assert np.all(np.isfinite(value)), (key, value)


@pytest.mark.parametrize('method', METHODS)
def test_identical_and_antipodal_ends(method):
    q = Rotation.from_euler('xyz', [0.3, -0.4, 1.0]).as_quat()
    for goal in (q, -q):
        traj = plan(q, goal, method=method, samples=20)
        assert_all_finite(traj)
        assert_same_rotations(traj.quaternions, np.tile(q, (20, 1)), atol=1e-12)
        assert np.allclose(traj.angular_velocity, 0, atol=1e-12)
        assert np.allclose(traj.angular_acceleration, 0, atol=1e-12)
        assert np.allclose(traj.speed, 0, atol=1e-12)


@pytest.mark.parametrize('method', METHODS)
def test_half_turns_have_no_nan(method):
    rng = np.random.default_rng(5)
    axes = [np.array([1.0, 0, 0]), np.array([0, 0, 1.0])] + list(rng.normal(size=(3, 3)))
    for axis in axes:
        goal = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.pi).as_quat()
        for start in (IDENTITY, Rotation.from_euler('ZXZ', [0.2, 0.4, 0.6]).as_quat()):
            goal_abs = (Rotation.from_quat(goal) * Rotation.from_quat(start)).as_quat()
            traj = plan(start, goal_abs, method=method, samples=21)
            assert_all_finite(traj)
            assert_same_rotations(traj.quaternions[[0, -1]], np.array([start, goal_abs]),
                                  atol=1e-9)
    traj = plan('rpy(0, 0, 0)', 'rpy(pi, 0, 0)', method=method, samples=21)
    assert_all_finite(traj)


def test_slerp_half_turn_is_a_half_turn():
    traj = plan('rpy(0, 0, 0)', 'rpy(pi, 0, 0)', method='slerp', samples=21)
    assert traj.metrics['path_angle'] == pytest.approx(np.pi, rel=1e-12)
    steps = angle_between(traj.quaternions[1:], traj.quaternions[:-1])
    assert np.allclose(steps, np.pi / 20, rtol=1e-9)
