"""The motion options of plan and compare: least time, the jerk limit, the initial state."""
import csv
import io
import json
import math

import numpy as np
import orient_traj as ot
import pytest
from scipy.spatial.transform import Rotation
from support import ruckig_motion, run_cli_batch

START = 'quaternion(0, 0, 0, 1)'
RATE = 1000.0
LIMITS = {'velocity': 3.0, 'acceleration': 10.0, 'jerk': 50.0}
LIMIT_FLAGS = ['--max-velocity', '3', '--max-acceleration', '10', '--max-jerk', '50']
LEAST_TIME = ['--duration', '0', '--rate', str(RATE)]
# Turns about a fixed axis: the rotation angle is the written one, whatever the axis, so the
# least time is the 1-D one over that angle. 2.3 rad reaches the speed limit, 0.4 rad only
# the acceleration limit, 0.05 rad neither (jerk alone).
AXES_ANGLES = [((0, 0, 1), 2.3), ((1, 2, 3), 2.3), ((-1, 0.5, 0.2), 0.4), ((0, 1, 0), 0.05)]
TURNS = [('axis_angle({}, {}, {}, {})'.format(*axis, angle), angle)
         for axis, angle in AXES_ANGLES]
# The goals, independently: a rotation vector along the axis.
GOALS = {text: Rotation.from_rotvec(angle * np.array(axis) / np.linalg.norm(axis)).as_quat()
         for (text, _), (axis, angle) in zip(TURNS, AXES_ANGLES)}


def plan_argv(goal, *args):
    return ['plan', '--start', START, '--goal', goal, *args]


def one_line(result, command, *fragments):
    """Assert `result` (status, out, err) is exit 2 with one ``orient-traj COMMAND`` line."""
    code, out, err = result
    assert 'Traceback' not in out + err, err
    assert code == 2, (code, out, err)
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'orient-traj {command}: error: '), err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def ruckig_duration(angle):
    """Return the time-optimal rest-to-rest duration over `angle` under LIMITS, by ruckig."""
    return ruckig_motion(angle, LIMITS['velocity'], LIMITS['acceleration'],
                         LIMITS['jerk']).duration


def grid_steps(duration, rate):
    """Return the sample steps a duration rounded up to the 1/rate grid may take."""
    steps = duration * rate
    # Only a duration within rounding of a grid point leaves the step in doubt.
    if abs(steps - round(steps)) < 1e-6:
        return {round(steps), round(steps) + 1}
    return {math.ceil(steps)}


@pytest.fixture(scope='module')
def least_time_runs():
    argvs = []
    for goal, _ in TURNS:
        argvs.append(plan_argv(goal, '--profile', 'scurve', *LEAST_TIME, *LIMIT_FLAGS,
                               '--format', 'json'))
        argvs.append(plan_argv(goal, '--profile', 'scurve', *LEAST_TIME, *LIMIT_FLAGS))
    results = run_cli_batch(argvs, timeout=300)
    return {goal: (results[2 * k], results[2 * k + 1]) for k, (goal, _) in enumerate(TURNS)}


@pytest.mark.parametrize('goal, angle', TURNS)
def test_duration_zero_is_the_least_time_ruckig_finds(goal, angle, least_time_runs):
    """A slerp + scurve plan over one turn lasts the 1-D optimum (ruckig), up to the grid."""
    as_json, as_csv = least_time_runs[goal]
    assert as_json[0] == 0 and as_csv[0] == 0, (as_json[2], as_csv[2])
    record = json.loads(as_json[1])
    rows = list(csv.DictReader(io.StringIO(as_csv[1])))
    steps = grid_steps(ruckig_duration(angle), RATE)
    for t in (record['t'], [float(row['t']) for row in rows]):
        assert len(t) - 1 in steps, (len(t), steps)
        assert t[-1] == pytest.approx((len(t) - 1) / RATE, abs=1e-12)
        np.testing.assert_allclose(np.diff(t), 1 / RATE, atol=1e-9)
    assert record['duration'] == pytest.approx(record['t'][-1], abs=1e-12)
    # The limits are kept at every sample, by the norms the json holds.
    for key, unit in (('angular_velocity', 'velocity'), ('angular_acceleration', 'acceleration'),
                      ('angular_jerk', 'jerk')):
        peak = np.linalg.norm(np.array(record[key]), axis=1).max()
        assert peak <= LIMITS[unit] * (1 + 1e-6), (key, peak)
    q = np.array(record['quaternions'])
    assert abs(abs(q[-1] @ GOALS[goal]) - 1) < 1e-9


def test_one_grid_step_less_than_the_least_time_breaks_a_limit():
    """The least time is least: the same plan one 1/rate step shorter is refused by a limit."""
    goal, angle = TURNS[0]
    steps = max(grid_steps(ruckig_duration(angle), RATE))
    shorter = (steps - 1) / RATE
    (result,) = run_cli_batch([plan_argv(goal, '--profile', 'scurve', '--duration',
                                         repr(shorter), '--rate', str(RATE), *LIMIT_FLAGS)])
    line = one_line(result, 'plan')
    assert any(name in line for name in ('max_velocity', 'max_acceleration', 'max_jerk')), line


def test_duration_zero_without_a_limit_or_a_rate_is_refused_in_one_line():
    """Least time needs a limit to be least under, and a rate to round up to."""
    goal = TURNS[0][0]
    cases = [
        (plan_argv(goal, *LEAST_TIME), 'plan',
         'duration: 0 (least time) needs --max-velocity, --max-acceleration or --max-jerk'),
        (plan_argv(goal, '--duration', '0', '--max-jerk', '50'), 'plan',
         'duration: 0 (least time) needs --rate'),
        (plan_argv(goal, '--duration', '-0.0', '--rate', '100'), 'plan',
         'duration: 0 (least time) needs --max-velocity'),
        (['compare', '--start', START, '--goal', goal, *LEAST_TIME], 'compare',
         'duration: 0 (least time) needs --max-velocity'),
        # A negative duration is the core's to refuse, as before.
        (plan_argv(goal, '--duration', '-1', '--rate', '100', '--max-jerk', '50'), 'plan',
         'duration: must be'),
    ]
    results = run_cli_batch([argv for argv, _, _ in cases])
    for (argv, command, said), result in zip(cases, results):
        one_line(result, command, said)
        assert not result[1], result[1]


BAD_VECTORS = ['1,2', '1,2,3,4', 'a,b,c', '1,2,nan', '1,inf,0', '', '1;2;3', '1,,2']


@pytest.mark.parametrize('flag', ['--initial-velocity', '--initial-acceleration'])
def test_bad_initial_state_text_names_the_flag_the_rule_and_the_value(flag):
    """Not three comma-separated finite numbers: one line naming the flag, exit 2."""
    argvs = [plan_argv(TURNS[0][0], '--method', 'spline', '--duration', '1', '--rate', '10',
                       f'{flag}={text}') for text in BAD_VECTORS]
    for text, result in zip(BAD_VECTORS, run_cli_batch(argvs)):
        one_line(result, 'plan', f'{flag}: must be three comma-separated finite numbers',
                 repr(text))


def test_bad_limit_flags_are_one_line_naming_the_flag():
    """A jerk limit that is no number, or not > 0: one line naming it, exit 2."""
    goal = TURNS[0][0]
    cases = [(plan_argv(goal, '--max-jerk', 'fast'), '--max-jerk'),
             (plan_argv(goal, '--max-jerk', '-1'), 'max_jerk'),
             (plan_argv(goal, '--max-jerk', '0'), 'max_jerk'),
             (plan_argv(goal, '--max-jerk', 'nan'), 'max_jerk'),
             (plan_argv(goal, '--max-jerk'), '--max-jerk')]
    results = run_cli_batch([argv for argv, _ in cases])
    for (argv, name), result in zip(cases, results):
        one_line(result, 'plan', name)


def test_an_initial_velocity_is_refused_off_the_spline_and_not_offered_by_compare():
    """Only spline takes an initial state; compare plans every method, so has no such flag."""
    goal = TURNS[0][0]
    results = run_cli_batch([
        plan_argv(goal, '--duration', '1', '--rate', '10', '--initial-velocity', '0.5,0,0'),
        plan_argv(goal, '--method', 'squad', '--duration', '1', '--rate', '10',
                  '--initial-acceleration', '0,0,1'),
        ['compare', '--start', START, '--goal', goal, '--initial-velocity', '0.5,0,0'],
    ])
    one_line(results[0], 'plan', 'initial_velocity')
    one_line(results[1], 'plan', 'initial_acceleration')
    one_line(results[2], 'compare', '--initial-velocity')


def test_the_spline_starts_with_the_initial_state_given():
    """--initial-velocity / --initial-acceleration reach the spline: ω(0) and α(0) are them."""
    omega0, alpha0 = np.array([0.5, -0.25, 0.125]), np.array([-1.0, 0.0, 0.5])
    (result,) = run_cli_batch([plan_argv(
        TURNS[1][0], '--via', 'axis_angle(1, 0, 0, 1)', '--method', 'spline', '--duration',
        '2', '--rate', '50', '--initial-velocity=' + ','.join(map(str, omega0)),
        '--initial-acceleration=' + ','.join(map(str, alpha0)), '--format', 'json')])
    assert result[0] == 0, result[2]
    record = json.loads(result[1])
    np.testing.assert_allclose(record['angular_velocity'][0], omega0, atol=1e-9)
    np.testing.assert_allclose(record['angular_acceleration'][0], alpha0, atol=1e-9)
    # At rest at the goal, as every plan ends.
    np.testing.assert_allclose(record['angular_velocity'][-1], 0, atol=1e-9)


def test_help_lists_every_method_and_profile_the_core_plans():
    """The help of plan and compare offers what plan() accepts, spline and scurve among it."""
    assert 'spline' in ot.METHODS and 'scurve' in ot.PROFILES
    plan_help, compare_help = run_cli_batch([['plan', '--help'], ['compare', '--help']])
    assert plan_help[0] == 0 and compare_help[0] == 0
    text = ' '.join(plan_help[1].split())
    for word in ot.METHODS + ot.PROFILES + ('--max-jerk', '--initial-velocity',
                                            '--initial-acceleration'):
        assert word in text, word
    text = ' '.join(compare_help[1].split())
    for word in ot.PROFILES + ('--max-jerk',):
        assert word in text, word
    assert '--initial-velocity' not in text


def test_compare_plans_every_method_the_spline_included_at_least_time(tmp_path):
    """
    Compare plans every method of METHODS, each in its own least time under the jerk limit.

    slerp + quintic over θ peaks at |j| = 60·θ/T³ (at t = 0): its least time is the T where
    that is the limit, rounded up to the grid.
    """
    angle, limit, rate = TURNS[1][1], 100.0, 50.0
    (result,) = run_cli_batch([['compare', '--start', START, '--goal', TURNS[1][0],
                                '--profile', 'quintic', '--duration', '0', '--rate', str(rate),
                                '--max-jerk', str(limit), '-o', str(tmp_path)]], timeout=300)
    assert result[0] == 0, result[2]
    with open(tmp_path / 'metrics.csv', encoding='utf-8') as stream:
        rows = {row['method']: row for row in csv.DictReader(stream)}
    assert list(rows) == list(ot.METHODS)
    for row in rows.values():
        assert float(row['max_angular_jerk']) <= limit * (1 + 1e-6), row
    (steps,) = grid_steps((60 * angle / limit) ** (1 / 3), rate)
    assert float(rows['slerp']['max_angular_jerk']) == pytest.approx(
        60 * angle / (steps / rate) ** 3, rel=1e-6)
