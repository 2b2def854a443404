"""Hostile arguments and plan files: plan, convert, compare and plot refuse them in one line."""
import json
import math
import os
import subprocess
import sys
import warnings

from geometry_msgs.msg import QuaternionStamped, TwistStamped
from hypothesis import given, settings, strategies as st
from mcap.writer import Writer
import numpy as np
import orient_traj as ot
from orient_traj import compare, plot
from orient_traj import series as series_module
from orient_traj import trajectory
from orient_traj.bag import decode
from orient_traj.timing import accel_time
import pytest
from rclpy.serialization import serialize_message
from support import run_cli_batch

CLI = os.path.join(os.path.dirname(sys.executable), 'orient-traj')
START, GOAL = 'rpy(0, 0, 0)', 'rpy(1, 2, 3)'
PLAN = ['plan', '--start', START, '--goal', GOAL]
MATH = '$\\frac{$'
MiB = 2 ** 20
PROPERTY = settings(derandomize=True, max_examples=300, deadline=None, database=None)
PNGS = ('sphere.png', 'speed.png', 'rates.png', 'frames.png')


def one_line(result, command, *fragments, status=2):
    """Assert `result` (status, out, err) is `status` with one ``orient-traj COMMAND`` line."""
    code, out, err = result
    assert 'Traceback' not in out + err, err
    assert code == status, (code, out, err)
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'orient-traj {command}: error: '), err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def run(*args, timeout=60):
    """Run the installed ``orient-traj`` in a subprocess; return (status, out, err)."""
    done = subprocess.run([CLI, *args], capture_output=True, text=True, timeout=timeout)
    return done.returncode, done.stdout, done.stderr


def plan_json(**changes):
    """Return a small plan json with `changes` made to its record."""
    record = ot.plan(START, GOAL, method='lerp', samples=20).to_dict()
    record.update(changes)
    return json.dumps(record)


def write_bag(path, topic, metadata=None, count=20):
    """Write `count` orientations on `topic` to an MCAP file, with an `orient_traj` record."""
    traj = ot.plan(START, GOAL, samples=count)
    with open(path, 'wb') as stream:
        writer = Writer(stream)
        writer.start(profile='ros2', library='test_hostile_cli')
        schema = writer.register_schema(decode.ORIENTATION_TYPE, 'ros2msg', b'')
        channel = writer.register_channel(topic, 'cdr', schema)
        if metadata is not None:
            writer.add_metadata('orient_traj', metadata)
        for i, t in enumerate(traj.t):
            ns = 1_765_500_000_000_000_000 + int(round(t * 1e9))
            msg = QuaternionStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            q = traj.quaternions[i]
            msg.quaternion.x, msg.quaternion.y, msg.quaternion.z, msg.quaternion.w = map(float, q)
            writer.add_message(channel, ns, serialize_message(msg), ns)
        writer.finish()


# --- plan: durations, rates and limits ---------------------------------------------------------

def test_plan_commands_that_overflowed_or_wrote_nan_are_refused_by_name():
    """Durations and rates past what float64 plans: one line naming the option, exit 2."""
    cases = [(['--duration', '1e200', '--rate', '1e200'], 'rate: must be from 1e-6 to 1e6 Hz'),
             (['--samples', '10', '--duration', '1e200', '--profile', 'cubic'],
              'duration: must be from 1e-6 to 1e6 s'),
             (['--samples', '10', '--duration', '1e200', '--profile', 'quintic'],
              'duration: must be from 1e-6 to 1e6 s'),
             (['--duration', '1e-200', '--profile', 'trapezoidal'], 'duration: must be from'),
             (['--duration', '1e-200', '--profile', 'trapezoidal', '--method', 'lin_matrix'],
              'duration: must be from'),
             (['--duration', '1', '--rate', '1e-7'], 'rate: must be from 1e-6'),
             (['--duration', '1e7', '--samples', '5'], 'duration: must be from'),
             (['--max-velocity', '1e10'], 'max_velocity: must be at most 1e9 rad/s'),
             (['--max-acceleration', '1e300', '--profile', 'trapezoidal'],
              'max_acceleration: must be at most 1e9 rad/s²'),
             (['--samples', '-5'], 'samples: must be a whole number from 2'),
             (['--method', 'x' * 3000], 'method: must be one of'),
             (['--profile', 'y' * 3000], 'profile: must be one of')]
    results = run_cli_batch([PLAN + args for args, _ in cases])
    for (args, said), result in zip(cases, results):
        line = one_line(result, 'plan', said)
        assert not result[1], result[1]
        assert len(line) < 300, line  # a long bad name is shown cut


def test_plan_library_refuses_the_same_bounds_for_every_entry_point():
    """plan() itself refuses them (the node and ~/plan call it): named, nothing returned."""
    for kwargs, name in (({'duration': 1e-200, 'samples': 3}, 'duration'),
                         ({'duration': 2e6}, 'duration'),
                         ({'duration': 1.0, 'rate': 1e200}, 'rate'),
                         ({'max_velocity': 2e9}, 'max_velocity'),
                         ({'max_acceleration': 1e300}, 'max_acceleration')):
        with pytest.raises(ot.OrientationError) as info:
            ot.plan(START, GOAL, **kwargs)
        assert str(info.value).startswith(f'{name}: must be'), str(info.value)


@pytest.mark.parametrize('acceleration', [4.0, 5.0, 1e3, 1e9, 1e16, 1e100, 1e300, math.inf])
def test_trapezoid_acceleration_phase_stays_within_the_limit(acceleration):
    """A large acceleration limit gives a phase > 0 whose acceleration keeps to it (no 0/0)."""
    ta = accel_time(1.0, acceleration=acceleration)
    assert 0 < ta <= 0.5
    assert 1 / ((1 - ta) * ta) <= acceleration * (1 + 1e-9)
    if acceleration < 1e10:  # the exact root, not a cancelled one
        assert acceleration * ta * (1 - ta) == pytest.approx(1, rel=1e-12)


angles = st.sampled_from([0.0, 1e-300, 1e-150, 1e-9, 1.0, math.pi - 1e-9, math.pi]) | \
    st.floats(0, math.pi)
axes = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 0.1)


def _quaternion(angle, axis):
    axis = np.asarray(axis) / np.linalg.norm(axis)
    return np.r_[np.sin(angle / 2) * axis, np.cos(angle / 2)]


keys = st.builds(_quaternion, angles, axes)
limits = st.none() | st.sampled_from([trajectory.MAX_LIMIT, 1e6, 1.0, 1e-300, 5e-324])


@PROPERTY
@given(points=st.lists(keys, min_size=2, max_size=4), method=st.sampled_from(ot.METHODS),
       profile=st.sampled_from(ot.PROFILES),
       duration=st.sampled_from([trajectory.MIN_DURATION, 1e-3, 1.0, trajectory.MAX_DURATION]),
       count=st.sampled_from([2, 3, 50]), timing=st.sampled_from(['samples', 'rate']),
       v_max=limits, a_max=limits)
def test_property_accepted_plans_are_finite(points, method, profile, duration, count, timing,
                                            v_max, a_max):
    """Every accepted plan at extreme but accepted values is finite, and its json strict."""
    sampling = {'samples': count} if timing == 'samples' else \
        {'rate': min(trajectory.MAX_RATE, (count - 1) / duration)}
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UserWarning)  # gimbal lock of lin_euler keys
        warnings.simplefilter('error', RuntimeWarning)  # an overflow on the way is a failure
        try:
            traj = ot.plan(points[0], points[-1], waypoints=points[1:-1], method=method,
                           profile=profile, duration=duration, max_velocity=v_max,
                           max_acceleration=a_max, **sampling)
        except ot.OrientationError as err:
            assert str(err).startswith(('max_velocity', 'max_acceleration')), str(err)
            return
    for name in ('t', 'quaternions', 'angular_velocity', 'angular_acceleration', 'angular_jerk',
                 'speed', 'positions'):
        assert np.isfinite(getattr(traj, name)).all(), name
    assert all(math.isfinite(traj.metrics[k]) for k in traj.metrics if k != 'speed_spread')
    json.loads(traj.to_json(), parse_constant=_refuse)


def test_positions_of_far_apart_matrices_stay_finite():
    """Translations of ±1e308 interpolate to finite positions (no inf − inf)."""
    far = 'matrix(1, 0, 0, {}, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1)'
    traj = ot.plan(far.format('1e308'), far.format('-1.7e308'), samples=7)
    assert np.isfinite(traj.positions).all()
    assert traj.positions[0, 0] == 1e308 and traj.positions[-1, 0] == -1.7e308


# --- plan --format json ------------------------------------------------------------------------

def _refuse(constant):
    raise AssertionError(f'not strict JSON: {constant}')


def test_plan_json_is_strict_with_null_for_an_infinite_metric(tmp_path):
    """A path that stops on the way has V max/min = inf: the json says null, not Infinity."""
    out = tmp_path / 'p.json'
    result = run_cli_batch([PLAN + ['--via', START, '--via', START, '--method', 'lerp',
                                    '--samples', '13', '--format', 'json', '-o', str(out)]])[0]
    assert result[0] == 0, result
    record = json.loads(out.read_text(), parse_constant=_refuse)
    assert record['metrics']['speed_spread'] is None
    assert ot.plan(START, GOAL, waypoints=[START, START], method='lerp',
                   samples=13).metrics['speed_spread'] == math.inf
    # The file still plots: the arrays are finite.
    assert series_module.load_series(str(out)).label == 'lerp linear'


# --- plot: titles ------------------------------------------------------------------------------

def test_plot_titles_use_known_names_only_and_plain_text(tmp_path):
    """A 300 KB or math-markup method is left out of titles; $ in file names is plain text."""
    long_method = tmp_path / 'long.json'
    long_method.write_text(plan_json(method=MATH * 40_000, profile=['cubic']))
    markup = tmp_path / f'{MATH}.csv'
    markup.write_text(ot.plan(START, GOAL, samples=20).to_csv())
    assert series_module.load_series(str(long_method)).label == 'plan json long.json'
    assert series_module.load_series(str(markup)).label == f'plan csv {MATH}.csv'
    for source in (long_method, markup):
        status, out, err = run('plot', str(source), '-o', str(tmp_path / source.stem),
                               timeout=60)
        assert status == 0 and 'Traceback' not in err, err
        assert sorted(os.listdir(tmp_path / source.stem)) == sorted(PNGS)


def test_plot_titles_from_a_bag_are_validated_and_cut(tmp_path):
    """A bag's method record is used only if known; its topic name is cut and plain."""
    topic = f'/{MATH}' + 'x' * 5000 + '\n/orientation'
    bag = tmp_path / 'b.mcap'
    write_bag(str(bag), topic, {'method': MATH * 1000, 'profile': 'quintic'})
    series = series_module.load_series(str(bag))
    assert series.label.startswith(f'quintic — /{MATH}xx') and '\n' not in series.label
    assert len(series.label) <= len('quintic — ') + series_module.MAX_SHOWN_NAME
    assert MATH * 2 not in series.label
    status, _, err = run('plot', str(bag), '-o', str(tmp_path / 'figs'))
    assert status == 0 and 'Traceback' not in err, err


def test_plot_functions_draw_math_markup_as_text(tmp_path):
    """Library titles and legend names with unbalanced $ draw instead of raising."""
    traj = ot.plan(START, GOAL, samples=10)
    plot.sphere_trace(traj.quaternions, str(tmp_path / 's.png'), title=MATH)
    plot.compare_rates([MATH, 'b$'], [traj.t] * 2, [traj.angular_velocity] * 2,
                       str(tmp_path / 'r.png'), title=MATH * 10_000)
    plot.compare_traces([MATH], [traj.quaternions], [traj.speed], str(tmp_path / 'c.png'))
    assert sorted(os.listdir(tmp_path)) == ['c.png', 'r.png', 's.png']


# --- plot: what a plan file may hold -----------------------------------------------------------

def _csv_overflowing_alpha():
    rows = [f'{i * 1e-320!r},0,0,0,1,{1e300 * (-1) ** i!r},0,0,0' for i in range(5)]
    return ','.join(trajectory.CSV_COLUMNS) + '\n' + '\n'.join(rows) + '\n'


@pytest.mark.parametrize('name, content, said', [
    ('deep.json', '[' * 100_000 + ']' * 100_000, 'nesting must be at most 16 deep'),
    ('deep_object.json', '{"t": ' * 50_000 + '1' + '}' * 50_000, 'nesting must be at most'),
    ('digits.json', '{"t": [' + '1' * 100_000 + ', 2]}', 'a number must be at most 100'),
    ('float.json', '{"t": [0.' + '3' * 5000 + ']}', 'a number must be at most 100'),
    ('digits.csv', ','.join(trajectory.CSV_COLUMNS) + '\n' + '1' * 100_000 + ',0\n',
     'line 2: a value must be at most 100 characters'),
    ('alpha.csv', _csv_overflowing_alpha(), 'angular_acceleration by differencing'),
])
def test_plan_files_past_the_bounds_are_one_line(tmp_path, name, content, said):
    """Deep nesting, overlong numbers, an overflowing α: refused before any figure."""
    path = tmp_path / name
    path.write_text(content)
    result = run_cli_batch([['plot', str(path), '-o', str(tmp_path / 'figs')]])[0]
    one_line(result, 'plot', name, said)
    assert not (tmp_path / 'figs').exists()


def test_nesting_inside_strings_is_not_nesting(tmp_path):
    """Brackets and digits inside a json string do not count against the bounds."""
    path = tmp_path / 'p.json'
    path.write_text(plan_json(method='[{' * 1000 + '"\\"' + '9' * 500))
    assert series_module.load_series(str(path)).label == 'linear'


def test_bag_with_more_samples_than_plot_draws_is_refused(tmp_path, monkeypatch):
    """Samples from a bag are counted as they are read and refused past MAX_PLOT_SAMPLES."""
    monkeypatch.setattr(series_module, 'MAX_PLOT_SAMPLES', 10)
    write_bag(str(tmp_path / 'b.mcap'), '/orient_traj/orientation', count=11)
    with pytest.raises(ot.OrientationError, match='plot draws at most 10 samples'):
        series_module.load_series(str(tmp_path / 'b.mcap'))


def test_bag_with_more_twists_than_plot_draws_is_refused(tmp_path, monkeypatch):
    """Twists are counted too: a bag of 2 orientations and many twists is refused, not kept."""
    monkeypatch.setattr(series_module, 'MAX_PLOT_SAMPLES', 10)
    path = tmp_path / 'twists.mcap'
    with open(path, 'wb') as stream:
        writer = Writer(stream)
        writer.start(profile='ros2', library='test_hostile_cli')
        channels = {}
        for topic, type_name in (('/o/orientation', decode.ORIENTATION_TYPE),
                                 ('/o/twist', decode.TWIST_TYPE)):
            schema = writer.register_schema(type_name, 'ros2msg', b'')
            channels[topic] = writer.register_channel(topic, 'cdr', schema)
        for i in range(2):
            msg = QuaternionStamped()
            msg.header.stamp.nanosec, msg.quaternion.w = i, 1.0
            writer.add_message(channels['/o/orientation'], i, serialize_message(msg), i)
        for i in range(11):
            msg = TwistStamped()
            msg.header.stamp.nanosec = 100 + i
            writer.add_message(channels['/o/twist'], 100 + i, serialize_message(msg), 100 + i)
        writer.finish()
    with pytest.raises(ot.OrientationError, match='/o/twist: plot draws at most 10 samples'):
        series_module.load_series(str(path))


_LIMITED = r"""
import contextlib, io, json, resource, sys, traceback
from orient_traj.cli import main
with open('/proc/self/status') as status:
    size = next(int(line.split()[1]) * 1024 for line in status if line.startswith('VmSize'))
limit = size + int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
err = io.StringIO()
with contextlib.redirect_stderr(err):
    try:
        status = main(json.loads(sys.argv[2]))
    except BaseException:
        traceback.print_exc()
        status = 1
print(json.dumps([status, '', err.getvalue()]))
"""


def test_plan_file_size_is_bounded_before_reading(tmp_path):
    """A 4 GiB plan file is refused by its size under a 256 MiB address-space margin."""
    big = tmp_path / 'big.csv'
    with open(big, 'wb') as stream:
        stream.write(','.join(trajectory.CSV_COLUMNS).encode() + b'\n')
        stream.truncate(4 * 1024 * MiB)  # sparse: no disk used
    argv = ['plot', str(big), '-o', str(tmp_path / 'figs')]
    env = dict(os.environ, OPENBLAS_NUM_THREADS='1')
    done = subprocess.run([sys.executable, '-c', _LIMITED, str(256 * MiB), json.dumps(argv)],
                          capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    one_line(json.loads(done.stdout), 'plot', 'big.csv',
             f'a plan file must be at most {series_module.MAX_PLAN_BYTES} bytes')


# --- plot: what the source may be --------------------------------------------------------------

def test_fifo_device_and_directory_sources_do_not_hang(tmp_path):
    """A FIFO or a device is refused without being read; a directory is read as a bag."""
    fifo = tmp_path / 'plan.csv'
    os.mkfifo(fifo)
    (tmp_path / 'x.mcap').mkdir()
    for source, said in ((fifo, 'must be a regular file or a bag directory, got a FIFO'),
                         ('/dev/zero', 'got a character device'),
                         (tmp_path / 'x.mcap', 'x.mcap')):
        one_line(run('plot', str(source), '-o', str(tmp_path / 'figs'), timeout=30), 'plot',
                 said)
    assert not (tmp_path / 'figs').exists()


# --- outputs that cannot be written, compare's size --------------------------------------------

def test_outputs_of_the_wrong_kind_are_one_line_status_1(tmp_path):
    """-o naming a file where a directory is needed (or the reverse) is an I/O error."""
    (tmp_path / 'file').write_text('')
    (tmp_path / 'dir').mkdir()
    source = tmp_path / 'p.csv'
    source.write_text(ot.plan(START, GOAL, samples=20).to_csv())
    results = run_cli_batch([
        ['plot', str(source), '-o', str(tmp_path / 'file')],
        ['compare', '--start', START, '--goal', GOAL, '--samples', '5', '-o',
         str(tmp_path / 'file')],
        PLAN + ['-o', str(tmp_path / 'dir')],
        ['convert', START, '--precision', '-1'],
    ])
    one_line(results[0], 'plot', 'file', 'not a directory', status=1)
    one_line(results[1], 'compare', 'file', 'not a directory', status=1)
    one_line(results[2], 'plan', 'dir', status=1)
    one_line(results[3], 'convert', 'precision: must be a whole number >= 0')
    assert (tmp_path / 'file').read_text() == ''


def test_compare_samples_are_bounded_before_planning(tmp_path):
    """Refuse compare samples past MAX_COMPARE_SAMPLES (five methods drawn) before planning."""
    for args in (['--samples', '2000000'], ['--duration', '1000', '--rate', '1000']):
        result = run_cli_batch([['compare', '--start', START, '--goal', GOAL, *args, '-o',
                                 str(tmp_path / 'out')]], timeout=30)[0]
        one_line(result, 'compare', f'samples: compare draws every method, so at most '
                 f'{compare.MAX_COMPARE_SAMPLES} samples each')
        assert 'planned' not in result[2]
    assert not (tmp_path / 'out').exists()


def _small_files():
    import resource
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))


@pytest.mark.parametrize('fmt', ['csv', 'json'])
def test_plan_o_leaves_the_old_file_whole_when_the_write_fails(tmp_path, fmt):
    # A file size limit (as a full disk would) cuts the plan's write: the old file stays.
    target = tmp_path / 'plan.out'
    target.write_text('precious\n')
    done = subprocess.run([CLI, 'plan', '--start', 'rpy(0, 0, 0)', '--goal', 'rpy(0, 0, 1)',
                           '--format', fmt, '-o', 'plan.out'], cwd=tmp_path,
                          preexec_fn=_small_files, capture_output=True, text=True)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        'orient-traj plan: error: cannot write -o plan.out: File too large']
    assert target.read_text() == 'precious\n'
    assert os.listdir(tmp_path) == ['plan.out']  # no part file left


def test_plan_o_writes_through_a_link_and_names_a_directory(tmp_path):
    (tmp_path / 'real.csv').write_text('old\n')
    os.symlink('real.csv', tmp_path / 'link.csv')
    os.mkdir(tmp_path / 'adir')
    argv = [CLI, 'plan', '--start', 'rpy(0, 0, 0)', '--goal', 'rpy(0, 0, 1)', '-o']
    done = subprocess.run(argv + ['link.csv'], cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0 and os.path.islink(tmp_path / 'link.csv')
    assert (tmp_path / 'real.csv').read_text().startswith('t,qx,qy,qz,qw')
    done = subprocess.run(argv + ['adir'], cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 1 and done.stderr.strip() == (
        'orient-traj plan: error: cannot write -o adir: it is a directory')


def test_times_whose_step_overflows_are_refused_in_one_line(tmp_path):
    source = tmp_path / 'span.csv'
    source.write_text('t,qx,qy,qz,qw,wx,wy,wz,speed\n'
                      '-1.7976931348623157e308,0,0,0,1,0,0,1,0.1\n'
                      '1.7976931348623157e308,0,0,0,1,0,0,1,0.1\n')
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # no overflow warning on the way
        with pytest.raises(ot.OrientationError) as caught:
            series_module.load_series(str(source))
    assert str(caught.value).endswith(
        't must step by finite amounts, sample 1 has t = 1.7976931348623157e+308 after '
        '-1.7976931348623157e+308')


@pytest.mark.parametrize('times', [['0', '0.25'], [False, True]])
def test_a_plan_json_of_text_or_booleans_for_numbers_is_refused(tmp_path, times):
    source = tmp_path / 'p.json'
    source.write_text(json.dumps({'t': times, 'quaternions': [[0, 0, 0, 1]] * 2,
                                  'angular_velocity': [[0, 0, 0]] * 2, 'speed': [0, 0]}))
    with pytest.raises(ot.OrientationError) as caught:
        series_module.load_series(str(source))
    assert str(caught.value).endswith(': t must be a list of numbers (or of rows of numbers)')


def test_a_source_name_is_shown_printable_and_short(tmp_path):
    for name in ('evil\n\x1b[31mred.csv', 'x' * 250 + '.csv'):
        with pytest.raises(ot.OrientationError) as caught:
            series_module.load_series(str(tmp_path / name))
        text = str(caught.value)
        assert '\n' not in text and '\x1b' not in text and len(text) < 260, text
        assert name[-20:] in text or 'red.csv' in text  # the file's own name


def test_a_plan_csv_of_too_many_short_rows_is_refused_before_it_is_split(tmp_path):
    source = tmp_path / 'rows.csv'
    rows = b'0,0,0,0,1,0,0,0,0\n' * (series_module.MAX_PLOT_SAMPLES + 2)
    source.write_bytes(b't,qx,qy,qz,qw,wx,wy,wz,speed\n' + rows)
    with pytest.raises(ot.OrientationError) as caught:
        series_module.load_series(str(source))
    assert str(caught.value).endswith(
        f': a plan csv must have at most {series_module.MAX_PLOT_SAMPLES} samples, got '
        f'{series_module.MAX_PLOT_SAMPLES + 2} lines of them')
