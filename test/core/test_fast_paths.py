"""The closed-form fast paths of slerp and squad, and the plan summary, against oracles."""
import numpy as np
from orient_traj import interpolate, summary
from orient_traj.jet import Jet
from orient_traj.rotations.quaternion import quaternion_conjugate, quaternion_multiply
import pytest
import quaternion  # numpy-quaternion: w, x, y, z order
from scipy.spatial.transform import Rotation, Slerp

DURATION = 2.0
# More samples than one block of the kernels, and not a multiple of one.
MANY = 20_001


def keys_of(seed, count):
    """Return ``count`` seeded random keys on the shortest path, each ≤ 1.5 rad from the last."""
    rng = np.random.default_rng(seed)
    rot = [Rotation.random(random_state=rng)]
    for _ in range(count - 1):
        axis = rng.normal(size=3)
        rot.append(Rotation.from_rotvec(axis / np.linalg.norm(axis) * rng.uniform(0.2, 1.5))
                   * rot[-1])
    return interpolate.shortest_path(np.array([r.as_quat() for r in rot]))


def smooth_share(t):
    """Return s = (1 − cos πτ)/2 over [0, DURATION] and its three time derivatives."""
    k = np.pi / DURATION
    return (1 - np.cos(k * t)) / 2, k * np.sin(k * t) / 2, k * k * np.cos(k * t) / 2, \
        -k ** 3 * np.sin(k * t) / 2


def linear_share(t):
    """Return s = t/DURATION and its three time derivatives."""
    return t / DURATION, np.full_like(t, 1 / DURATION), np.zeros_like(t), np.zeros_like(t)


def sampled(keys, count, share, order=None):
    """Segment index and local-parameter jet of ``count`` samples, optionally reordered."""
    s, ds, dds, ddds = share(np.linspace(0.0, DURATION, count))
    n = len(keys) - 1
    seg, local = interpolate.segments(n, s)
    if order is not None:
        seg, local, ds, dds, ddds = (x[order] for x in (seg, local, ds, dds, ddds))
    return seg, Jet(local, ds * n, dds * n, ddds * n)


def assert_same(got, want, rtol=1e-12):
    """
    Assert quaternions, ω, α and j equal their counterparts to ``rtol`` of their scale.

    The scale of a rate of order k is that of ω to the k (and at least 1): rounding in α of
    a turn at ω is of the order of ε·ω², whatever α itself is.
    """
    rate = max(1.0, np.abs(want[1]).max())
    for order, (g, w) in enumerate(zip(got, want)):
        assert g.shape == w.shape
        np.testing.assert_allclose(g, w, rtol=0, atol=rtol * rate ** order)


CASES = [(2, 1001, None), (3, MANY, None), (6, 4001, 'shuffled'), (40, MANY, None)]


@pytest.mark.parametrize('share', [linear_share, smooth_share])
@pytest.mark.parametrize('count,samples,order', CASES)
def test_squad_kinematics_are_those_of_the_squad_jet(count, samples, order, share):
    """The closed form (4-sphere slerp of the two slerps) equals a ⊗ exp(g·log(a* ⊗ b)) in jets."""
    keys = keys_of(count, count)
    rng = np.random.default_rng(count)
    permutation = rng.permutation(samples) if order else None
    seg, h = sampled(keys, samples, share, permutation)
    want = interpolate.kinematics(interpolate.squad(keys, seg, h))
    assert_same(interpolate.squad_kinematics(keys, seg, h), want, rtol=1e-11)


@pytest.mark.parametrize('share', [linear_share, smooth_share])
@pytest.mark.parametrize('count,samples,order', CASES)
def test_slerp_kinematics_are_those_of_the_slerp_jet(count, samples, order, share):
    """The closed form (a constant turn times ḣ, ḧ, h⃛) equals the slerp jet's kinematics."""
    keys = keys_of(count + 1, count)
    rng = np.random.default_rng(count)
    seg, h = sampled(keys, samples, share, rng.permutation(samples) if order else None)
    want = interpolate.kinematics(interpolate.slerp(keys, seg, h))
    got = interpolate.slerp_kinematics(keys, seg, h)
    # The jet's quaternions are sign-continuous in sample order, the closed form's need not be.
    signs = np.sign(np.einsum('ij,ij->i', got[0], want[0]))[:, None]
    assert_same((got[0] * signs,) + got[1:], want)


@pytest.mark.parametrize('random_keys', [False, True])
def test_squad_rates_are_the_derivatives_of_the_samples(random_keys):
    """ω from q, α from ω and j from α by central differences, away from the joins."""
    # Random keys bend enough for a·b to go below 0.9 (the log's closed form) on 40 % of s.
    keys = interpolate.shortest_path(Rotation.random(4, random_state=28).as_quat()) \
        if random_keys else keys_of(5, 2)
    samples = 60_001
    seg, h = sampled(keys, samples, smooth_share)
    q, omega, alpha, jerk = interpolate.squad_kinematics(keys, seg, h)
    dt = DURATION / (samples - 1)

    def central(x):
        return (x[2:] - x[:-2]) / (2 * dt)

    wxyz = quaternion.as_quat_array(np.roll(q, 1, axis=1))
    dq = quaternion.as_quat_array(np.roll(central(q), 1, axis=1))
    differenced = np.roll(quaternion.as_float_array(2 * dq * np.conjugate(wxyz[1:-1])), -1,
                          axis=1)[:, :3]
    # α and j jump where segments join (squad is C¹ there).
    inner = np.abs(np.diff(seg))[1:] + np.abs(np.diff(seg))[:-1] == 0
    inner &= np.convolve(inner, np.ones(5), 'same') == 5
    for analytic, numeric in ((omega, differenced), (alpha, central(omega)),
                              (jerk, central(alpha))):
        scale = max(1.0, np.abs(analytic).max())
        assert np.abs(analytic[1:-1] - numeric)[inner].max() <= 1e-6 * scale


def test_squad_waypoints_are_samples_and_rates_are_continuous_there():
    """Keys are hit exactly; ω is continuous through them (squad is C¹)."""
    keys = keys_of(9, 5)
    samples = 4 * 2000 + 1
    seg, h = sampled(keys, samples, linear_share)
    q, omega, _, _ = interpolate.squad_kinematics(keys, seg, h)
    joins = np.arange(5) * 2000
    np.testing.assert_allclose(np.abs(np.einsum('ij,ij->i', q[joins], keys)), 1.0, atol=1e-14)
    step = np.abs(np.diff(omega, axis=0)).max(axis=1)
    assert step[joins[1:-1] - 1].max() <= 4 * np.median(step) + 1e-12


def test_slerp_kinematics_hand_value():
    """One segment about a fixed axis: ω = ḣ·θ·axis in the parent frame, α = ḧ·θ·axis."""
    start = Rotation.from_euler('ZYX', [0.4, -0.3, 0.9])
    axis = np.array([2.0, -1.0, 2.0]) / 3.0
    keys = np.array([start.as_quat(), (start * Rotation.from_rotvec(1.2 * axis)).as_quat()])
    keys = interpolate.shortest_path(keys)
    seg, h = sampled(keys, MANY, smooth_share)
    q, omega, alpha, jerk = interpolate.slerp_kinematics(keys, seg, h)
    world = start.apply(axis) * 1.2
    np.testing.assert_allclose(omega, np.outer(h.d, world), atol=1e-13)
    np.testing.assert_allclose(alpha, np.outer(h.dd, world), atol=1e-13)
    np.testing.assert_allclose(jerk, np.outer(h.ddd, world), atol=1e-12)
    want = Slerp([0, 1], Rotation.from_quat(keys))(h.v).as_quat()
    np.testing.assert_allclose(np.abs(np.einsum('ij,ij->i', q, want)), 1.0, atol=1e-14)


def test_slerp_kinematics_under_a_linear_profile_have_zero_alpha_and_jerk():
    """A constant ḣ: α and j are exactly zero, ω the segment's constant turn rate."""
    keys = keys_of(3, 3)
    seg, h = sampled(keys, MANY, linear_share)
    _, omega, alpha, jerk = interpolate.slerp_kinematics(keys, seg, h)
    assert not alpha.any() and not jerk.any()
    assert np.ptp(omega[seg == 1], axis=0).max() <= 1e-15


def test_kinematics_are_the_quaternion_products_and_sign_continuous():
    """ω = 2·vec(q̇ ⊗ q*), α = 2·vec(q̈ ⊗ q*), j = 2·vec(q⃛ ⊗ q* + q̈ ⊗ q̇*), across blocks."""
    keys = keys_of(4, 4)
    seg, h = sampled(keys, MANY, smooth_share)
    jet = interpolate.lerp(keys, seg, h)
    # Flip the sign of a stretch of samples (a jet of −q is the same rotation).
    flipped = np.ones(MANY)
    flipped[9000:15000] = -1.0
    jet = Jet.of(jet.c * flipped[None, :, None])
    q, omega, alpha, jerk = interpolate.kinematics(jet)
    conj = quaternion_conjugate(jet.v)
    want = (2 * quaternion_multiply(jet.d, conj)[:, :3],
            2 * quaternion_multiply(jet.dd, conj)[:, :3],
            2 * (quaternion_multiply(jet.ddd, conj) +
                 quaternion_multiply(jet.dd, quaternion_conjugate(jet.d)))[:, :3])
    assert_same((omega, alpha, jerk), want)
    assert (np.einsum('ij,ij->i', q[1:], q[:-1]) > 0).all()
    np.testing.assert_allclose(np.abs(q), np.abs(jet.v), atol=0)


@pytest.mark.parametrize('count,samples', [(2, 3), (2, MANY), (5, MANY), (60, 1001)])
def test_slerp_samples_match_scipy(count, samples):
    """slerp_samples is scipy's Slerp, piecewise over equal shares of s."""
    keys = keys_of(count + 7, count)
    s = np.sort(np.random.default_rng(count).uniform(0, 1, samples))
    s[[0, -1]] = 0.0, 1.0
    seg, h = (np.zeros(samples, int), s) if count == 2 else interpolate.segments(count - 1, s)
    want = np.empty((samples, 4))
    for i in range(count - 1):
        mask = seg == i
        want[mask] = Slerp([0, 1], Rotation.from_quat(keys[i:i + 2]))(h[mask]).as_quat()
    got = interpolate.slerp_samples(keys, s)
    np.testing.assert_allclose(np.abs(np.einsum('ij,ij->i', got, want)), 1.0, atol=1e-13)


@pytest.mark.parametrize('count,samples', [(2, 101), (4, MANY), (30, 3001)])
def test_squad_samples_match_numpy_quaternion(count, samples):
    """squad_samples is the paper's squad, evaluated with numpy-quaternion's exp and log."""
    keys = keys_of(count + 3, count)
    q = quaternion.as_quat_array(np.roll(keys, 1, axis=1))
    controls = q.copy()
    for i in range(1, count - 1):
        inv = q[i].inverse()
        controls[i] = q[i] * np.exp(-(np.log(inv * q[i + 1]) + np.log(inv * q[i - 1])) / 4)
    s = np.linspace(0, 1, samples)
    seg, h = interpolate.segments(count - 1, s)

    def slerp(p, r, x):
        return p * np.exp(np.log(np.conjugate(p) * r) * x)

    a = slerp(q[seg], q[seg + 1], h)
    want = np.roll(quaternion.as_float_array(
        slerp(a, slerp(controls[seg], controls[seg + 1], h), 2 * h * (1 - h))), -1, axis=1)
    got = interpolate.squad_samples(keys, s)
    np.testing.assert_allclose(np.abs(np.einsum('ij,ij->i', got, want)), 1.0, atol=1e-13)
    jet = interpolate.squad(keys, seg, Jet(h, np.ones_like(h)))
    np.testing.assert_allclose(got, jet.v, atol=1e-14)


def derivatives(function, x, step):
    """
    Return ``function`` and its first three derivatives at ``x``, by differences.

    Central differences, Richardson-extrapolated: the error is O(step⁴).
    """
    def once(k):
        points = function(x[:, None] + k * step * np.arange(-2, 3))
        return ((points[:, 3] - points[:, 1]) / (2 * k * step),
                (points[:, 3] - 2 * points[:, 2] + points[:, 1]) / (k * step) ** 2,
                (points[:, 4] - 2 * points[:, 3] + 2 * points[:, 1] - points[:, 0]) /
                (2 * (k * step) ** 3))
    fine, coarse = once(1), once(2)
    return [function(x)] + [(4 * f - c) / 3 for f, c in zip(fine, coarse)]


@pytest.mark.parametrize('name,function,points,step', [
    ('acos', lambda w: np.arccos(w) / np.sqrt(1 - w * w), np.linspace(0.5, 0.97, 60), 5e-3),
    ('sinc', lambda n: np.sinc(np.sqrt(n) / np.pi), np.linspace(0.05, 4.0, 60), 1e-2),
    ('cos', lambda n: np.cos(np.sqrt(n)), np.linspace(0.05, 4.0, 60), 1e-2)])
def test_log_and_exp_scalar_functions_on_both_sides_of_their_series(name, function, points,
                                                                    step):
    """f(w) = acos(w)/√(1 − w²), sin(√n)/√n, cos(√n) and three derivatives, series or not."""
    got = {'acos': lambda: interpolate._acos_ratio(points),
           'sinc': lambda: interpolate._sinc_cos(points)[:4],
           'cos': lambda: interpolate._sinc_cos(points)[4:]}[name]()
    want = derivatives(function, points, step)
    for order, (g, w) in enumerate(zip(got, want)):
        np.testing.assert_allclose(g, w, rtol=[1e-14, 1e-9, 1e-7, 1e-5][order], atol=1e-9)


def test_segments_of_one_segment_snap_only_its_ends():
    """Within 1e-9 of a whole number a sample is put on it; elsewhere s is kept as it is."""
    near = np.concatenate([np.linspace(-3e-9, 3e-9, 6001), np.linspace(1 - 3e-9, 1 + 3e-9, 6001),
                           [1 - 1e-9, np.nextafter(1 - 1e-9, 0), 1e-9, 2 + 5e-10, -1.5]])
    s = np.concatenate([near, np.random.default_rng(1).uniform(-0.5, 1.5, 1000)])
    seg, local = interpolate.segments(1, s)
    assert seg.dtype == np.intp and not seg.any()
    nearest = np.round(s)
    np.testing.assert_array_equal(local, np.where(np.abs(s - nearest) < 1e-9, nearest, s))
    assert local is not s


@pytest.mark.parametrize('rows', [1, 2, 16_384, 16_385, 40_000])
@pytest.mark.parametrize('width', [1, 3, 4])
def test_norms_peaks_and_normalize_match_numpy(rows, width):
    """Row norms, their maximum and in-place normalisation, across block boundaries."""
    a = np.random.default_rng(rows + width).normal(size=(rows, width))
    want = np.linalg.norm(a, axis=1)
    np.testing.assert_allclose(summary.norms(a), want, rtol=1e-15)
    assert summary.peak_norm(a) == pytest.approx(want.max(), rel=1e-15)
    b = a.copy()
    assert summary.normalize(b) is b
    np.testing.assert_allclose(b, a / want[:, None], rtol=1e-15)


@pytest.mark.parametrize('samples', [1, 2, 3, 16_385, 16_386, 40_000])
def test_summary_is_the_papers_speed_and_the_metrics(samples):
    """V is the mean chord to the neighbours, the path angle Σ 4·asin(chord/2), peaks the norms."""
    rng = np.random.default_rng(samples)
    q = np.cumsum(rng.normal(scale=1e-3, size=(samples, 4)), axis=0) + [0.1, 0.2, 0.3, 0.9]
    q /= np.linalg.norm(q, axis=1)[:, None]
    omega, alpha, jerk = (rng.normal(size=(samples, 3)) * k for k in (1, 2, 3))
    keys = q[[0, -1]]
    speed, metrics = summary.summarize(keys, q, omega, alpha, jerk)
    chords = np.linalg.norm(np.diff(q, axis=0), axis=1)
    if samples == 1:
        want = np.zeros(1)
    else:
        want = (np.r_[chords[:1], chords] + np.r_[chords, chords[-1:]]) / 2
    np.testing.assert_allclose(speed, want, rtol=1e-14)
    np.testing.assert_allclose(summary.chordal_speed(q), want, rtol=1e-14)
    assert metrics['path_angle'] == pytest.approx(4 * np.arcsin(chords / 2).sum(), rel=1e-13)
    for name, x in (('velocity', omega), ('acceleration', alpha), ('jerk', jerk)):
        assert metrics[f'max_angular_{name}'] == pytest.approx(
            np.linalg.norm(x, axis=1).max(), rel=1e-15)


def test_peak_norm_keeps_what_numpy_keeps():
    """A NaN or an infinite row is the peak, as numpy's max of the norms says."""
    for bad in (np.nan, np.inf):
        a = np.random.default_rng(2).normal(size=(40_000, 3))
        a[-3, 1] = bad
        assert np.isnan(summary.peak_norm(a)) if np.isnan(bad) else summary.peak_norm(a) == bad


@pytest.mark.parametrize('turn', [0.0, 1e-9, np.pi, np.pi - 1e-7])
def test_fast_paths_at_no_turn_and_at_half_turns(turn):
    """Keys that are equal, nearly equal or a half turn apart: finite, and as the jets say."""
    start = Rotation.from_euler('xyz', [0.3, -0.2, 1.0])
    middle = start * Rotation.from_rotvec([0.0, 0.0, turn])
    goal = middle * Rotation.from_rotvec([turn, 0.0, 0.0])
    keys = interpolate.shortest_path(np.array([start.as_quat(), middle.as_quat(),
                                               goal.as_quat()]))
    seg, h = sampled(keys, 2001, smooth_share)
    for fast, jet in ((interpolate.squad_kinematics, interpolate.squad),
                      (interpolate.slerp_kinematics, interpolate.slerp)):
        got = fast(keys, seg, h)
        assert all(np.isfinite(x).all() for x in got)
        want = interpolate.kinematics(jet(keys, seg, h))
        signs = np.sign(np.einsum('ij,ij->i', got[0], want[0]))[:, None]
        assert_same((got[0] * signs,) + got[1:], want, rtol=1e-9)
