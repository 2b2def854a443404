"""Conversions of every orientation kind to and from quaternions, checked against scipy."""
import warnings

import numpy as np
import orient_traj as ot
import pytest
from scipy.spatial.transform import Rotation

N_RANDOM = 1000
TAIT_BRYAN = ('xyz', 'xzy', 'yxz', 'yzx', 'zxy', 'zyx')
PROPER = ('xyx', 'xzx', 'yxy', 'yzy', 'zxz', 'zyz')
SEQUENCES = tuple(s for base in TAIT_BRYAN + PROPER for s in (base, base.upper()))
ALIASES = {'WUW': 'ZXZ', 'WVW': 'ZYZ'}


def random_rotations(seed, n=N_RANDOM):
    """Return n seeded uniformly random scipy rotations."""
    return Rotation.random(n, random_state=np.random.default_rng(seed))


def assert_same_rotation(got, want, atol=1e-10):
    """Assert xyzw quaternions got and want are the same rotations (q and -q are equal)."""
    got = np.asarray(got, dtype=float)
    want = np.asarray(want, dtype=float)
    assert got.shape == want.shape
    dots = np.abs(np.sum(got * want, axis=-1))
    dist = np.minimum(np.linalg.norm(got - want, axis=-1), np.linalg.norm(got + want, axis=-1))
    worst = int(np.argmax(np.atleast_1d(dist)))
    assert np.all(dist <= atol), (
        f'worst pair #{worst}: got {np.atleast_2d(got)[worst]}, want {np.atleast_2d(want)[worst]}'
        f' (|dot| = {np.atleast_1d(dots)[worst]})')


def wrapped(diff, period=2 * np.pi):
    """Return angle differences wrapped into [-period/2, period/2)."""
    return (np.asarray(diff) + period / 2) % period - period / 2


def assert_angles(got, want, atol=1e-9, period=2 * np.pi):
    """Assert angle arrays agree modulo the period."""
    got = np.asarray(got, dtype=float)
    assert got.shape == np.shape(want)
    err = np.abs(wrapped(got - want, period))
    where = np.unravel_index(err.argmax(), err.shape)
    assert np.all(err <= atol), f'max angle error {err.max()} at {where}'


def scipy_euler(rot, seq, degrees=False):
    """Return scipy's Euler angles with its gimbal-lock warning silenced."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        return rot.as_euler(seq, degrees=degrees)


def lock_angle(seq):
    """Return the middle angles at which the sequence is in gimbal lock."""
    return (-np.pi / 2, np.pi / 2) if seq.lower() in TAIT_BRYAN else (0.0, np.pi)


# --- Euler: 12 sequences x intrinsic / extrinsic, both directions -----------------------------

@pytest.mark.parametrize('seq', SEQUENCES)
def test_euler_to_quaternion_matches_scipy(seq):
    rng = np.random.default_rng(sum(map(ord, seq)))
    # Angles well outside the output ranges too: the input side accepts any angle.
    angles = rng.uniform(-2 * np.pi, 2 * np.pi, size=(N_RANDOM, 3))
    got = ot.to_quaternion('euler_' + seq, angles)
    assert got.shape == (N_RANDOM, 4)
    assert_same_rotation(got, Rotation.from_euler(seq, angles).as_quat())
    assert np.allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-12, rtol=0)


@pytest.mark.parametrize('seq', SEQUENCES)
def test_euler_from_quaternion_matches_scipy_and_ranges(seq):
    rot = random_rotations(1 + sum(map(ord, seq)))
    with warnings.catch_warnings():
        # Random rotations are far from gimbal lock: no warning may be raised here.
        warnings.simplefilter('error')
        got = ot.from_quaternion(rot.as_quat(), 'euler_' + seq)
    assert got.shape == (N_RANDOM, 3)
    assert_angles(got, rot.as_euler(seq))
    assert np.all(np.abs(got[:, [0, 2]]) <= np.pi + 1e-12)
    lo, hi = (-np.pi / 2, np.pi / 2) if seq.lower() in TAIT_BRYAN else (0.0, np.pi)
    assert np.all(got[:, 1] >= lo - 1e-12) and np.all(got[:, 1] <= hi + 1e-12)
    # The middle angle has no wrap-around: it must equal scipy's without reduction.
    assert np.allclose(got[:, 1], rot.as_euler(seq)[:, 1], atol=1e-9, rtol=0)


@pytest.mark.parametrize('seq', SEQUENCES)
def test_euler_deg_kinds_match_scipy(seq):
    rng = np.random.default_rng(7 + sum(map(ord, seq)))
    degrees = rng.uniform(-360, 360, size=(N_RANDOM, 3))
    got = ot.to_quaternion('euler_' + seq + '_deg', degrees)
    assert_same_rotation(got, Rotation.from_euler(seq, degrees, degrees=True).as_quat())
    rot = random_rotations(11 + sum(map(ord, seq)))
    out = ot.from_quaternion(rot.as_quat(), 'euler_' + seq + '_deg')
    assert_angles(out, rot.as_euler(seq, degrees=True), atol=1e-7, period=360.0)


@pytest.mark.parametrize('alias', sorted(ALIASES))
def test_aliases_are_their_sequences(alias):
    seq = ALIASES[alias]
    rng = np.random.default_rng(3)
    angles = rng.uniform(-np.pi, np.pi, size=(N_RANDOM, 3))
    assert_same_rotation(ot.to_quaternion('euler_' + alias, angles),
                         Rotation.from_euler(seq, angles).as_quat())
    rot = random_rotations(4)
    assert_angles(ot.from_quaternion(rot.as_quat(), 'euler_' + alias), rot.as_euler(seq))
    assert_angles(ot.from_quaternion(rot.as_quat(), 'euler_' + alias + '_deg'),
                  rot.as_euler(seq, degrees=True), atol=1e-7, period=360.0)


def test_rpy_is_extrinsic_xyz():
    rng = np.random.default_rng(5)
    angles = rng.uniform(-np.pi, np.pi, size=(N_RANDOM, 3))
    want = Rotation.from_euler('xyz', angles).as_quat()
    assert_same_rotation(ot.to_quaternion('rpy', angles), want)
    assert_same_rotation(ot.to_quaternion('rpy', angles), ot.to_quaternion('euler_xyz', angles))
    assert_same_rotation(ot.to_quaternion('rpy_deg', np.degrees(angles)), want)
    rot = random_rotations(6)
    assert_angles(ot.from_quaternion(rot.as_quat(), 'rpy'), rot.as_euler('xyz'))
    assert_angles(ot.from_quaternion(rot.as_quat(), 'rpy_deg'), rot.as_euler('xyz', degrees=True),
                  atol=1e-7, period=360.0)


def test_rpy_single_hand_value():
    # REP 103: yaw 90 degrees about the fixed z axis is (0, 0, sin 45, cos 45).
    h = np.sqrt(0.5)
    assert_same_rotation(ot.to_quaternion('rpy', [0.0, 0.0, np.pi / 2]), [0.0, 0.0, h, h])
    assert_same_rotation(ot.to_quaternion('rpy_deg', [90.0, 0.0, 0.0]), [h, 0.0, 0.0, h])


# --- the other kinds ---------------------------------------------------------------------------

def test_quaternion_kinds_both_orders():
    rot = random_rotations(20)
    xyzw = rot.as_quat()
    wxyz = np.roll(xyzw, 1, axis=1)
    assert_same_rotation(ot.to_quaternion('quaternion', xyzw), xyzw)
    assert_same_rotation(ot.to_quaternion('quaternion_wxyz', wxyz), xyzw)
    out = ot.from_quaternion(xyzw, 'quaternion')
    assert out.shape == (N_RANDOM, 4)
    assert_same_rotation(out, xyzw)
    out = ot.from_quaternion(xyzw, 'quaternion_wxyz')
    assert out.shape == (N_RANDOM, 4)
    assert_same_rotation(np.roll(out, -1, axis=1), xyzw)
    assert np.allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-12, rtol=0)


def test_quaternion_input_within_tolerance_is_normalized():
    rot = random_rotations(21)
    xyzw = rot.as_quat() * 1.005
    got = ot.to_quaternion('quaternion', xyzw)
    assert np.allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-12, rtol=0)
    assert_same_rotation(got, rot.as_quat())


def test_matrix_both_directions():
    rot = random_rotations(30)
    mats = rot.as_matrix().reshape(N_RANDOM, 9)
    assert_same_rotation(ot.to_quaternion('matrix', mats), rot.as_quat())
    out = ot.from_quaternion(rot.as_quat(), 'matrix')
    assert out.shape == (N_RANDOM, 9)
    assert np.allclose(out, mats, atol=1e-12, rtol=0)


def test_matrix_homogeneous_4x4():
    rot = random_rotations(31)
    homo = np.zeros((N_RANDOM, 4, 4))
    homo[:, :3, :3] = rot.as_matrix()
    homo[:, :3, 3] = np.random.default_rng(31).normal(size=(N_RANDOM, 3))
    homo[:, 3, 3] = 1.0
    assert_same_rotation(ot.to_quaternion('matrix', homo.reshape(N_RANDOM, 16)), rot.as_quat())


def test_rotation_vector_both_directions():
    rng = np.random.default_rng(40)
    # Lengths up to 3 pi: the input side accepts any length.
    vecs = rng.normal(size=(N_RANDOM, 3))
    vecs *= rng.uniform(0, 3 * np.pi, size=(N_RANDOM, 1)) / np.linalg.norm(vecs, axis=1)[:, None]
    assert_same_rotation(ot.to_quaternion('rotation_vector', vecs),
                         Rotation.from_rotvec(vecs).as_quat())
    assert_same_rotation(ot.to_quaternion('rotation_vector_deg', np.degrees(vecs)),
                         Rotation.from_rotvec(vecs).as_quat())
    rot = random_rotations(41)
    out = ot.from_quaternion(rot.as_quat(), 'rotation_vector')
    assert out.shape == (N_RANDOM, 3)
    assert np.all(np.linalg.norm(out, axis=1) <= np.pi + 1e-12)
    assert np.allclose(out, rot.as_rotvec(), atol=1e-9, rtol=0)
    out = ot.from_quaternion(rot.as_quat(), 'rotation_vector_deg')
    assert np.allclose(out, rot.as_rotvec(degrees=True), atol=1e-7, rtol=0)


def test_axis_angle_both_directions():
    rng = np.random.default_rng(50)
    axes = rng.normal(size=(N_RANDOM, 3)) * rng.uniform(0.1, 10, size=(N_RANDOM, 1))
    angles = rng.uniform(-2 * np.pi, 2 * np.pi, size=N_RANDOM)
    want = Rotation.from_rotvec(axes / np.linalg.norm(axes, axis=1)[:, None] * angles[:, None])
    values = np.column_stack([axes, angles])
    # The axis need not be unit length.
    assert_same_rotation(ot.to_quaternion('axis_angle', values), want.as_quat())
    deg_values = np.column_stack([axes, np.degrees(angles)])
    assert_same_rotation(ot.to_quaternion('axis_angle_deg', deg_values), want.as_quat())
    rot = random_rotations(51)
    out = ot.from_quaternion(rot.as_quat(), 'axis_angle')
    assert out.shape == (N_RANDOM, 4)
    assert np.allclose(np.linalg.norm(out[:, :3], axis=1), 1.0, atol=1e-12, rtol=0)
    assert np.all(out[:, 3] >= 0) and np.all(out[:, 3] <= np.pi + 1e-12)
    rv = rot.as_rotvec()
    assert np.allclose(out[:, 3], np.linalg.norm(rv, axis=1), atol=1e-9, rtol=0)
    assert np.allclose(out[:, :3], rv / np.linalg.norm(rv, axis=1)[:, None], atol=1e-9, rtol=0)
    out = ot.from_quaternion(rot.as_quat(), 'axis_angle_deg')
    assert np.allclose(out[:, 3], np.linalg.norm(rot.as_rotvec(degrees=True), axis=1),
                       atol=1e-7, rtol=0)
    assert np.allclose(out[:, :3], rv / np.linalg.norm(rv, axis=1)[:, None], atol=1e-9, rtol=0)


def test_axis_angle_zero_angle_is_identity_whatever_the_axis():
    values = np.array([[0.0707, 0.7071, 0.7071, 0.0], [0.0, 0.0, 0.0, 0.0], [5.0, -3.0, 1.0, 0.0]])
    got = ot.to_quaternion('axis_angle', values)
    assert_same_rotation(got, np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)), atol=1e-15)


def test_identity_to_axis_angle_and_rotation_vector_is_finite():
    out = ot.from_quaternion(np.array([0.0, 0.0, 0.0, 1.0]), 'axis_angle')
    assert out.shape == (4,)
    assert np.all(np.isfinite(out)) and out[3] == 0.0
    assert np.isclose(np.linalg.norm(out[:3]), 1.0)
    assert np.array_equal(ot.from_quaternion(np.array([0.0, 0.0, 0.0, 1.0]), 'rotation_vector'),
                          np.zeros(3))


# --- shapes ------------------------------------------------------------------------------------

KIND_WIDTHS = [('quaternion', 4), ('quaternion_wxyz', 4), ('matrix', 9), ('euler_ZXZ', 3),
               ('euler_zyx_deg', 3), ('euler_WUW', 3), ('rpy', 3), ('rpy_deg', 3),
               ('axis_angle', 4), ('axis_angle_deg', 4), ('rotation_vector', 3),
               ('rotation_vector_deg', 3)]


@pytest.mark.parametrize('kind,width', KIND_WIDTHS)
def test_single_and_vectorized_shapes_agree(kind, width):
    rot = random_rotations(60, n=5)
    quats = rot.as_quat()
    many = ot.from_quaternion(quats, kind)
    assert many.shape == (5, width)
    for i in range(5):
        one = ot.from_quaternion(quats[i], kind)
        assert one.shape == (width,)
        assert np.allclose(one, many[i], atol=1e-12, rtol=0)
        back = ot.to_quaternion(kind, one)
        assert back.shape == (4,)
        assert_same_rotation(back, quats[i], atol=1e-9)
    assert ot.to_quaternion(kind, many).shape == (5, 4)
    assert_same_rotation(ot.to_quaternion(kind, many), quats, atol=1e-9)


@pytest.mark.parametrize('kind', ['quaternion_deg', 'matrix_deg', 'euler_ZZX', 'euler_xYz',
                                  'euler_XYZW', 'foo', 'euler_', 'rpy_rad'])
def test_bad_kinds_are_refused_both_directions(kind):
    values = np.zeros(9 if kind.startswith('matrix') else 4 if kind.startswith('quat') else 3)
    with pytest.raises(ot.OrientationError, match='(?i)' + kind.split('_')[-1]):
        ot.to_quaternion(kind, values)
    with pytest.raises(ot.OrientationError, match='(?i)' + kind.split('_')[-1]):
        ot.from_quaternion(np.array([0.0, 0.0, 0.0, 1.0]), kind)


@pytest.mark.parametrize('kind,values', [('rpy', np.zeros(2)), ('rpy', np.zeros((4, 4))),
                                         ('quaternion', np.zeros(3)), ('matrix', np.eye(4)[0]),
                                         ('axis_angle', np.zeros((2, 3)))])
def test_wrong_width_is_refused(kind, values):
    with pytest.raises(ot.OrientationError):
        ot.to_quaternion(kind, values)


@pytest.mark.parametrize('kind,values', [('rpy', [np.nan, 0, 0]), ('rpy', [0, np.inf, 0]),
                                         ('quaternion', [0, 0, 0, np.nan]),
                                         ('quaternion', [0, 0, 0, 0]),
                                         ('axis_angle', [0, 0, 0, 1.0]),
                                         ('matrix', [1, 0, 0, 0, 1, 0, 0, 0, -1])])
def test_bad_values_are_refused(kind, values):
    with pytest.raises(ot.OrientationError):
        ot.to_quaternion(kind, np.array(values, dtype=float))


def test_orientation_error_is_value_error():
    assert issubclass(ot.OrientationError, ValueError)


# --- gimbal lock -------------------------------------------------------------------------------

def lock_rotations(seq, middle, offset=0.0):
    """Return 50 rotations whose middle angle sits offset rad from the lock value middle."""
    rng = np.random.default_rng(int(100 * middle) + sum(map(ord, seq)))
    angles = rng.uniform(-np.pi, np.pi, size=(50, 3))
    angles[:, 1] = middle - offset if middle > 0 else middle + offset
    return Rotation.from_euler(seq, angles)


@pytest.mark.parametrize('seq', SEQUENCES)
def test_gimbal_lock_exact_matches_scipy_with_warning(seq):
    for middle in lock_angle(seq):
        rot = lock_rotations(seq, middle)
        with pytest.warns(UserWarning):
            got = ot.from_quaternion(rot.as_quat(), 'euler_' + seq)
        assert np.all(np.isfinite(got))
        assert np.allclose(got[:, 2], 0.0, atol=1e-12, rtol=0), 'third angle must be 0 at lock'
        assert_angles(got, scipy_euler(rot, seq), atol=1e-7)
        assert_same_rotation(ot.to_quaternion('euler_' + seq, got), rot.as_quat(), atol=1e-7)
        with pytest.warns(UserWarning):
            again = ot.from_quaternion(rot.as_quat(), 'euler_' + seq)
        assert np.array_equal(got, again)


@pytest.mark.parametrize('seq', SEQUENCES)
def test_gimbal_lock_single_sample_and_deg(seq):
    rot = lock_rotations(seq, lock_angle(seq)[1])[0]
    with pytest.warns(UserWarning):
        got = ot.from_quaternion(rot.as_quat(), 'euler_' + seq + '_deg')
    assert got.shape == (3,) and np.all(np.isfinite(got)) and abs(got[2]) < 1e-10
    assert_angles(got, scipy_euler(rot, seq, degrees=True), atol=1e-5, period=360.0)


@pytest.mark.parametrize('seq', SEQUENCES)
def test_gimbal_lock_within_1e6_warns_and_sets_third_angle_zero(seq):
    # Contract: within 1e-6 rad of the lock (scipy itself only acts within 1e-7).
    for middle in lock_angle(seq):
        for offset in (1e-9, 5e-7):
            rot = lock_rotations(seq, middle, offset)
            with pytest.warns(UserWarning):
                got = ot.from_quaternion(rot.as_quat(), 'euler_' + seq)
            assert np.all(np.isfinite(got))
            assert np.allclose(got[:, 2], 0.0, atol=1e-12, rtol=0), (seq, middle, offset)
            # The deterministic answer is within the lock distance of the true rotation.
            assert_same_rotation(ot.to_quaternion('euler_' + seq, got), rot.as_quat(),
                                 atol=2 * offset + 1e-9)


@pytest.mark.parametrize('seq', SEQUENCES)
def test_no_warning_farther_from_lock(seq):
    for middle in lock_angle(seq):
        for offset in (1e-5, 1e-3):
            rot = lock_rotations(seq, middle, offset)
            with warnings.catch_warnings():
                warnings.simplefilter('error')
                got = ot.from_quaternion(rot.as_quat(), 'euler_' + seq)
            # Ill-conditioned this close to the lock: error grows like eps / offset.
            assert_angles(got, rot.as_euler(seq), atol=1e-6)


@pytest.mark.parametrize('seq', SEQUENCES)
def test_gimbal_lock_rounding_never_gives_nan(seq):
    # Quaternions a rounding error off unit length push arcsin/arccos arguments past 1.
    rot = lock_rotations(seq, lock_angle(seq)[0])
    quats = rot.as_quat()
    scales = 1.0 + np.array([-4, -2, -1, 1, 2, 4] * 9)[:50] * np.finfo(float).eps
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        got = ot.from_quaternion(quats * scales[:, None], 'euler_' + seq)
        got_deg = ot.from_quaternion(quats * scales[:, None], 'euler_' + seq + '_deg')
    assert np.all(np.isfinite(got)) and np.all(np.isfinite(got_deg))
    for kind in ('axis_angle', 'rotation_vector', 'matrix'):
        assert np.all(np.isfinite(ot.from_quaternion(quats * scales[:, None], kind)))


# --- the boundary rotations: half turns, quarter turns, identity -------------------------------

def boundary_rotations():
    """Return identity, half and quarter turns about axes and diagonals, as xyzw rows."""
    axes = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, -1], [1, 1, 1], [-1, 2, 0.5]]
    vecs = [np.zeros(3)]
    for axis in axes:
        axis = np.array(axis, dtype=float) / np.linalg.norm(axis)
        vecs += [axis * np.pi, -axis * np.pi, axis * np.pi / 2, -axis * np.pi / 2]
    return Rotation.from_rotvec(vecs).as_quat()


@pytest.mark.parametrize('seq', SEQUENCES)
def test_boundary_rotations_keep_the_output_ranges(seq):
    quats = boundary_rotations()
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UserWarning)
        got = ot.from_quaternion(quats, 'euler_' + seq)
        want = scipy_euler(Rotation.from_quat(quats), seq)
    assert np.all(np.isfinite(got))
    lo, hi = (-np.pi / 2, np.pi / 2) if seq.lower() in TAIT_BRYAN else (0.0, np.pi)
    bad = np.flatnonzero((got[:, 1] < lo - 1e-12) | (got[:, 1] > hi + 1e-12))
    assert bad.size == 0, (f'middle angle out of [{lo:.4f}, {hi:.4f}]: quaternion {quats[bad[0]]}'
                           f' -> {got[bad[0]]}, scipy {want[bad[0]]}')
    assert np.all(np.abs(got[:, [0, 2]]) <= np.pi + 1e-12)
    assert np.allclose(got[:, 1], want[:, 1], atol=1e-7, rtol=0)
    assert_angles(got, want, atol=1e-7)
    assert_same_rotation(ot.to_quaternion('euler_' + seq, got), quats, atol=1e-7)


@pytest.mark.parametrize('kind', ['axis_angle', 'rotation_vector'])
def test_boundary_rotations_axis_angle_ranges(kind):
    quats = boundary_rotations()
    got = ot.from_quaternion(quats, kind)
    assert np.all(np.isfinite(got))
    if kind == 'axis_angle':
        assert np.all((got[:, 3] >= 0) & (got[:, 3] <= np.pi + 1e-12))
        assert np.allclose(np.linalg.norm(got[:, :3], axis=1), 1.0, atol=1e-12)
    else:
        assert np.all(np.linalg.norm(got, axis=1) <= np.pi + 1e-12)
    assert_same_rotation(ot.to_quaternion(kind, got), quats, atol=1e-12)
