"""Following a goal from a moving state: `Replan` against the state, the limits and a search."""
import re

import numpy as np
import orient_traj as ot
from orient_traj import spline
from orient_traj.follow import Replan
import pytest
from scipy.spatial.transform import Rotation

LIMIT_NAMES = ('max_velocity', 'max_acceleration', 'max_jerk')
# Each binds a different limit at the least time: velocity, acceleration, jerk.
LIMIT_SETS = ((2.0, 6.0, 40.0), (3.0, 2.0, 50.0), (3.0, 20.0, 5.0))
# The brute-force search of the least time: every span on a coarse grid (s), then a fine
# one over the coarse step before the first span found, with more samples per span.
COARSE_S, FINE_S = 1e-2, 2.5e-4
COARSE_SPANS = np.arange(1, 2001) * COARSE_S
COARSE_SAMPLES, FINE_SAMPLES = 256, 2048


def limits_of(values):
    return dict(zip(LIMIT_NAMES, values))


def moving_state(seed, limits, share=0.6):
    """Return a seeded start (q, ω, α) at `share` of the limits, and a goal."""
    rng = np.random.default_rng(seed)
    q, goal = Rotation.random(2, random_state=seed).as_quat()
    omega, alpha = rng.normal(size=(2, 3))
    omega *= share * limits[0] / np.linalg.norm(omega)
    # Within what the jerk limit can take back before the velocity limit is reached.
    alpha *= share * min(limits[1], np.sqrt(limits[0] * limits[2])) / np.linalg.norm(alpha)
    return q, omega, alpha, goal


def norms(x):
    return np.linalg.norm(x, axis=1)


def least_by_search(replan, omega, alpha, limits):
    """Return the shortest span on the search's grids whose peaks keep every limit."""
    def first_kept(spans, samples):
        top = spline.peaks(replan.keys, spans, omega, alpha, samples)
        kept = (top <= np.asarray(limits)).all(axis=1)
        assert kept.any()
        return spans[np.argmax(kept)]

    coarse = first_kept(COARSE_SPANS, COARSE_SAMPLES)
    fine = coarse - COARSE_S + np.arange(1, round(COARSE_S / FINE_S) + 1) * FINE_S
    return first_kept(fine, FINE_SAMPLES)


CASES = [(seed, limits, rate) for seed, (limits, rate) in enumerate(
    [(LIMIT_SETS[0], 500.0), (LIMIT_SETS[0], 200.0), (LIMIT_SETS[1], 200.0),
     (LIMIT_SETS[1], 500.0), (LIMIT_SETS[2], 200.0), (LIMIT_SETS[2], 300.0)])]


@pytest.mark.parametrize('seed, limits, rate', CASES)
def test_a_replan_goes_from_the_state_to_the_goal_within_the_limits(seed, limits, rate):
    """The first sample is the given state, the last the goal at rest, every sample in limits."""
    q, omega, alpha, goal = moving_state(seed, limits)
    replan = Replan(q, omega, alpha, goal, rate, limits=limits_of(limits))
    t, quats, w, a, j = replan.fill()
    assert replan.count == len(t) == round(replan.duration * rate) + 1
    np.testing.assert_array_equal(t, np.arange(replan.count) / rate)
    np.testing.assert_allclose(quats[0], q, atol=1e-9)
    np.testing.assert_allclose(w[0], omega, atol=1e-9)
    np.testing.assert_allclose(a[0], alpha, atol=1e-9)
    assert abs(abs(quats[-1] @ goal) - 1) < 1e-9
    np.testing.assert_array_equal(w[-1], 0.0)
    np.testing.assert_array_equal(a[-1], 0.0)
    np.testing.assert_allclose(norms(quats), 1.0, atol=1e-12)
    for x, limit in zip((w, a, j), limits):
        assert norms(x).max() <= limit * (1 + 1e-6)


@pytest.mark.parametrize('seed, limits, rate', CASES)
def test_the_least_time_matches_a_brute_force_search(seed, limits, rate):
    """The least time is the shortest span a fine search over spans finds within the limits."""
    q, omega, alpha, goal = moving_state(seed, limits)
    replan = Replan(q, omega, alpha, goal, rate, limits=limits_of(limits))
    assert replan.least
    truth = least_by_search(replan, omega, alpha, limits)
    assert abs(replan.duration - truth) <= 1e-2 * truth, (replan.duration, truth)


@pytest.mark.parametrize('seed, limits, rate', CASES[::2])
def test_a_duration_that_keeps_the_limits_is_kept(seed, limits, rate):
    """A fixed duration the search finds within every limit is the plan's length."""
    q, omega, alpha, goal = moving_state(seed, limits)
    least = Replan(q, omega, alpha, goal, rate, limits=limits_of(limits))
    duration = np.ceil(1.5 * least.duration * rate) / rate
    top = spline.peaks(least.keys, np.array([duration]), omega, alpha, 4096)[0]
    assert (top <= 0.9 * np.asarray(limits)).all()
    replan = Replan(q, omega, alpha, goal, rate, duration=duration, limits=limits_of(limits))
    assert not replan.least
    assert replan.duration == duration and replan.count == round(duration * rate) + 1
    t, quats, w, a, _ = replan.fill()
    assert abs(abs(quats[-1] @ goal) - 1) < 1e-9 and not w[-1].any() and not a[-1].any()
    # Too short for the limits: the least time instead.
    short = Replan(q, omega, alpha, goal, rate, duration=least.duration / 2,
                   limits=limits_of(limits))
    assert short.least and short.duration == least.duration


@pytest.mark.parametrize('seed, limits, rate', CASES)
def test_samples_are_continuous_by_finite_differences(seed, limits, rate):
    """q, ω and α of consecutive samples agree with the rates between them (a C² motion)."""
    q, omega, alpha, goal = moving_state(seed, limits, share=0.8)
    _, quats, w, a, j = Replan(q, omega, alpha, goal, rate, limits=limits_of(limits)).fill()
    h = 1 / rate
    v_max, a_max, j_max = limits
    rotations = Rotation.from_quat(quats)
    step = norms((rotations[1:] * rotations[:-1].inv()).as_rotvec())
    # Mean value bounds: no step is longer than its rate's limit allows.
    assert step.max() <= v_max * h * (1 + 1e-6)
    assert norms(np.diff(w, axis=0)).max() <= a_max * h * (1 + 1e-6)
    assert norms(np.diff(a, axis=0)).max() <= j_max * h * (1 + 1e-6)
    # The trapezoid rule between samples: the rotation vector of each step is h times the
    # mean ω up to h³(|j|/12 + |ω||α|) (its error plus the commutator term), and each step of
    # ω is h times the mean α up to h³/12 the largest change of jerk (estimated from j).
    turn = (rotations[1:] * rotations[:-1].inv()).as_rotvec()
    assert norms(turn - h * (w[1:] + w[:-1]) / 2).max() <= h**3 * (j_max / 12 + v_max * a_max)
    jerk_rate = norms(np.diff(j, axis=0)).max() / h
    assert norms(np.diff(w, axis=0) - h * (a[1:] + a[:-1]) / 2).max() <= \
        2 * h**3 * jerk_rate / 12 + 1e-12


def test_blocks_sampled_late_equal_the_whole_plan():
    """sample(first, stop) in any blocks gives the same rows as fill(), before and after it."""
    q, omega, alpha, goal = moving_state(7, LIMIT_SETS[0])
    args = (q, omega, alpha, goal, 500.0)
    lazy = Replan(*args, limits=limits_of(LIMIT_SETS[0]))
    whole = Replan(*args, limits=limits_of(LIMIT_SETS[0])).fill()
    assert lazy.count == len(whole[0])
    cuts = [0, 1, 64, 65, 300, lazy.count - 1, lazy.count]
    for first, stop in zip(cuts[:-1], cuts[1:]):
        block = lazy.sample(first, stop)
        for part, full in zip(block, whole):
            np.testing.assert_allclose(part, full[first:stop], rtol=0, atol=1e-12)
    # Beyond the end: clipped to it.
    assert len(lazy.sample(lazy.count - 2, lazy.count + 10)[0]) == 2
    filled = lazy.fill()
    for first, stop in zip(cuts[:-1], cuts[1:]):
        for part, full in zip(lazy.sample(first, stop), filled):
            np.testing.assert_array_equal(part, full[first:stop])


GOOD = {'orientation': [0.0, 0.0, 0.0, 1.0], 'velocity': [0.5, 0.0, 0.0],
        'acceleration': [0.0, 1.0, 0.0], 'goal': [1.0, 0.0, 0.0, 0.0]}


@pytest.mark.parametrize('change, named', [
    ({'goal': [0.0, 0.0, 0.0, 2.0]}, 'goal: must be a unit quaternion'),
    ({'goal': [0.0, 0.0, 0.0, 0.0]}, 'goal: must be a unit quaternion'),
    ({'orientation': [0.0, np.nan, 0.0, 1.0]}, 'orientation: must be a unit quaternion'),
    ({'velocity': [np.nan, 0.0, 0.0]}, 'initial_velocity: '),
    ({'acceleration': [0.0, np.inf, 0.0]}, 'initial_acceleration: '),
    ({'velocity': ['a', 0.0, 0.0]}, 'initial_velocity: must be three finite numbers'),
    ({'acceleration': np.array([0.0, 1j, 0.0])},
     'initial_acceleration: must be three finite numbers'),
    ({'goal': [0.0, 0.0, 1j, 1.0]}, 'goal: must be a unit quaternion'),
    ({'orientation': ['0', '0', '0', '1']}, 'orientation: must be a unit quaternion'),
    ({'velocity': [0.0, 2.5, 0.0]}, 'initial_velocity: must be within max_velocity=2'),
    ({'acceleration': [6.5, 0.0, 0.0]},
     'initial_acceleration: must be within max_acceleration=6'),
    ({'velocity': [0.0, 0.0, 0.0], 'acceleration': [0.0, 0.0, 0.0],
      'limits': (1e-6, 1e-6, 1e-6)}, 'goal: must be reachable within'),
])
def test_bad_inputs_are_one_line_naming_the_input(change, named):
    """A bad goal or state is refused in one line that names it, its rule and its value."""
    args = {**GOOD, 'limits': LIMIT_SETS[0], **change}
    with pytest.raises(ot.OrientationError) as caught:
        Replan(args['orientation'], args['velocity'], args['acceleration'], args['goal'],
               200.0, limits=limits_of(args['limits']))
    text = str(caught.value)
    assert text.startswith(named), text
    assert '\n' not in text and len(text.split(': ')) >= 3, text


@pytest.mark.parametrize('kwargs, named', [
    ({'rate': 50j}, 'rate: must be a finite number > 0: 50j'),
    ({'rate': 0}, 'rate: must be a finite number > 0: 0'),
    ({'rate': '50'}, "rate: must be a finite number > 0: '50'"),
    ({'duration': float('nan')}, 'duration: must be a finite number > 0: nan'),
    ({'limits': {'max_velocity': '3'}}, "max_velocity: must be a finite number > 0: '3'"),
])
def test_bad_rates_durations_and_limits_are_refused_in_one_line(kwargs, named):
    args = {'rate': 200.0, 'limits': limits_of(LIMIT_SETS[0]), **kwargs}
    with pytest.raises(ot.OrientationError) as caught:
        Replan(GOOD['orientation'], GOOD['velocity'], GOOD['acceleration'], GOOD['goal'],
               args.pop('rate'), **args)
    assert str(caught.value) == named


def test_without_a_duration_or_a_limit_it_is_refused():
    """A moving start needs a length: a duration or a limit."""
    with pytest.raises(ot.OrientationError, match='^duration: .*: neither is set$'):
        Replan(GOOD['orientation'], GOOD['velocity'], GOOD['acceleration'], GOOD['goal'],
               200.0)


def test_an_unreachable_goal_is_refused_with_the_true_limit():
    """The refusal of a goal too far for the limits states the limit itself, 86400 s."""
    with pytest.raises(ot.OrientationError) as caught:
        Replan(GOOD['orientation'], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], GOOD['goal'], 200.0,
               limits=limits_of((1e-6, 1e-6, 1e-6)))
    rule = str(caught.value).split(': ')[1]
    assert float(re.search(r'within (\S+) s', rule).group(1)) == 86_400.0, rule


def test_a_plan_of_more_samples_than_any_plan_may_hold_is_refused():
    """3 s at 1 MHz is 3,000,001 samples: beyond MAX_SAMPLES, refused before it is sampled."""
    with pytest.raises(ot.OrientationError) as caught:
        Replan(GOOD['orientation'], GOOD['velocity'], GOOD['acceleration'], GOOD['goal'],
               1e6, duration=3.0)
    assert str(caught.value) == (f'goal: must be reachable within {ot.MAX_SAMPLES} samples: '
                                 '3000001 samples at 1e+06 Hz')
