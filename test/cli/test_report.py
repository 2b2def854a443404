"""`plot` and `compare`: figures from plans and bags, the metrics table."""
import csv
import io
import json
import os
import subprocess
import sys

from geometry_msgs.msg import QuaternionStamped, TwistStamped
from mcap.writer import Writer
import numpy as np
import orient_traj as ot
from orient_traj import compare
from orient_traj.bag import decode
from orient_traj.cli import plot as plot_command
from orient_traj.series import DIFFERENCED_ALPHA, load_series
import pytest
from rclpy.serialization import serialize_message
from scipy.spatial.transform import Rotation

TABLE1_START = 'euler_WUW(0, 0, 0)'
TABLE1_GOAL = 'euler_WUW(0, 2.3562, -pi/2)'
CLI = os.path.join(os.path.dirname(sys.executable), 'orient-traj')
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
PLOTS = ('sphere.png', 'speed.png', 'rates.png', 'frames.png')
START_NS = 1_765_500_000_123_456_789


def run(*args, cwd=None):
    return subprocess.run([CLI, *args], capture_output=True, text=True, cwd=cwd, timeout=60)


def assert_pngs(directory, names, min_bytes=15_000):
    for name in names:
        path = os.path.join(directory, name)
        with open(path, 'rb') as stream:
            assert stream.read(8) == PNG_SIGNATURE, path
        assert os.path.getsize(path) > min_bytes, path


def one_error_line(stderr, *needles):
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert 'Traceback' not in stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def chordal_v(q):
    """Compute the paper's V written out: mean distance to the neighbours, one-sided at ends."""
    d = [np.linalg.norm(q[i + 1] - q[i]) for i in range(len(q) - 1)]
    return np.array([d[0]] + [(d[i - 1] + d[i]) / 2 for i in range(1, len(d))] + [d[-1]])


def write_bag(path, traj, *, twists=True):
    """Record a trajectory as a ros2 MCAP the way the node's topics look (independent writer)."""
    with open(path, 'wb') as stream:
        writer = Writer(stream)
        writer.start(profile='ros2', library='test_report')
        schemas = {name: writer.register_schema(name, 'ros2msg', b'')
                   for name in (decode.ORIENTATION_TYPE, decode.TWIST_TYPE)}
        orientation = writer.register_channel('/orient_traj/orientation', 'cdr',
                                              schemas[decode.ORIENTATION_TYPE])
        twist = writer.register_channel('/orient_traj/twist', 'cdr', schemas[decode.TWIST_TYPE])
        for i, t in enumerate(traj.t):
            ns = START_NS + int(round(t * 1e9))
            msg = QuaternionStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            msg.header.frame_id = 'world'
            # Flip every other sign: the same rotations, as a careless publisher may send.
            q = traj.quaternions[i] * (-1 if i % 2 else 1)
            msg.quaternion.x, msg.quaternion.y, msg.quaternion.z, msg.quaternion.w = map(float, q)
            writer.add_message(orientation, ns, serialize_message(msg), ns)
            if twists:
                tw = TwistStamped()
                tw.header = msg.header
                w = traj.angular_velocity[i]
                tw.twist.angular.x, tw.twist.angular.y, tw.twist.angular.z = map(float, w)
                writer.add_message(twist, ns, serialize_message(tw), ns)
        writer.finish()


@pytest.fixture(scope='module')
def compared(tmp_path_factory):
    out = tmp_path_factory.mktemp('compare')
    lines = []
    result = compare.compare_case(TABLE1_START, TABLE1_GOAL, str(out), progress=lines.append)
    return out, result, lines


def test_compare_case_writes_figures_and_tables(compared):
    out, result, lines = compared
    assert sorted(os.listdir(out)) == ['angular_rates.png', 'compare.png', 'metrics.csv',
                                       'metrics.md']
    assert result['files'] == {name: os.path.join(str(out), name) for name in os.listdir(out)}
    assert_pngs(out, ('compare.png', 'angular_rates.png'))
    assert list(result['trajectories']) == list(ot.METHODS)
    assert all(len(t) == 100 for t in result['trajectories'].values())
    assert [line.split()[1] for line in lines if line.startswith('planned')] == list(ot.METHODS)


def test_compare_case_takes_waypoints_as_an_array(tmp_path):
    # Rows of quaternions, as the Python API takes them everywhere (an array has no truth
    # value for `or`).
    via = np.array([[0.0, 0.0, 0.6, 0.8], [0.0, 0.6, 0.0, 0.8]])
    result = compare.compare_case([0.0, 0.0, 0.0, 1.0],
                                  TABLE1_GOAL, str(tmp_path), samples=20, waypoints=via)
    with open(tmp_path / 'metrics.md') as text:
        assert text.read().count('via ') == 2
    assert all(len(t.keys) == 4 for t in result['trajectories'].values())


def test_metrics_table_against_recomputed_truth(compared):
    out, result, _ = compared
    with open(out / 'metrics.csv', newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert list(rows[0]) == list(compare.METRIC_COLUMNS)
    assert [row['method'] for row in rows] == list(ot.METHODS)
    table = {row['method']: {k: float(v) for k, v in row.items() if k != 'method'}
             for row in rows}
    goal = Rotation.from_euler('ZXZ', [0, 2.3562, -np.pi / 2])
    angle = goal.magnitude()
    for method, traj in result['trajectories'].items():
        q = traj.quaternions
        v = chordal_v(q)
        dots = np.abs(np.einsum('ij,ij->i', q[1:], q[:-1]))
        truth = {
            'path_angle': 2 * np.arccos(np.minimum(dots, 1)).sum(),
            'speed_spread': v[1:-1].max() / v[1:-1].min(),
            'max_angular_velocity': np.linalg.norm(traj.angular_velocity, axis=1).max(),
            'max_angular_acceleration': np.linalg.norm(traj.angular_acceleration, axis=1).max(),
            'max_angular_jerk': np.linalg.norm(traj.angular_jerk, axis=1).max(),
            'duration': traj.t[-1],
        }
        for name, value in truth.items():
            assert table[method][name] == pytest.approx(value, rel=1e-6, abs=1e-9), \
                (method, name)
    # The paper's verdicts, measured: slerp geodesic at constant speed, lerp faster mid-way.
    assert table['slerp']['speed_spread'] == pytest.approx(1, abs=1e-9)
    assert table['slerp']['path_angle'] == pytest.approx(angle, abs=1e-9)
    assert table['slerp']['max_angular_velocity'] == pytest.approx(angle, abs=1e-9)
    assert table['lerp']['speed_spread'] > 1.2
    assert table['lin_euler']['path_angle'] > angle + 0.1
    # lin_matrix's raw matrices (1 − h)·I + h·R, h = i/99, are not rotations.
    h = np.linspace(0, 1, 100)[:, None, None]
    m = (1 - h) * np.eye(3) + h * goal.as_matrix()
    defect = np.linalg.norm(np.swapaxes(m, 1, 2) @ m - np.eye(3), axis=(1, 2)).max()
    assert table['lin_matrix']['orthonormality_defect'] == pytest.approx(defect, rel=1e-9)
    assert defect > 1
    for method in ('lin_euler', 'lerp', 'slerp', 'squad', 'spline'):
        assert table[method]['orthonormality_defect'] == 0


def test_markdown_table_has_the_csv_values(compared):
    out, result, _ = compared
    md = (out / 'metrics.md').read_text()
    assert result['table'] in md and TABLE1_GOAL in md
    lines = result['table'].splitlines()
    assert [c.strip() for c in lines[0].strip('|').split('|')] == list(compare.METRIC_COLUMNS)
    for line, row in zip(lines[2:], result['rows']):
        cells = [c.strip() for c in line.strip('|').split('|')]
        assert cells[0] == row['method']
        for cell, name in zip(cells[1:], compare.METRIC_COLUMNS[1:]):
            assert float(cell) == pytest.approx(row[name], rel=1e-5, abs=1e-12)
    assert len(lines) == 2 + len(ot.METHODS)


def test_compare_command(tmp_path):
    out = tmp_path / 'cmp'
    proc = run('compare', '--start', 'rpy(0, 0, 0)', '--goal', 'rpy_deg(0, 90, 0)',
               '--via', 'rpy_deg(90, 0, 0)', '--samples', '41', '-o', str(out))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith('| method | path_angle |')
    assert f'planned squad (5/{len(ot.METHODS)})' in proc.stderr
    for name in ('compare.png', 'angular_rates.png', 'metrics.md', 'metrics.csv'):
        assert f'wrote {out / name}' in proc.stdout
    rows = list(csv.DictReader(io.StringIO((out / 'metrics.csv').read_text())))
    for row in rows:
        traj = ot.plan('rpy(0, 0, 0)', 'rpy_deg(0, 90, 0)', waypoints=['rpy_deg(90, 0, 0)'],
                       method=row['method'], samples=41)
        assert float(row['max_angular_velocity']) == traj.metrics['max_angular_velocity']


def test_compare_command_bad_input(tmp_path):
    proc = run('compare', '--start', TABLE1_START, '--goal',
               'matrix(0, 1, 0, 0.7071, 1, -0.7071, -0.7071, 0, -0.7071)', '-o',
               str(tmp_path / 'x'))
    assert proc.returncode == 2
    one_error_line(proc.stderr, 'goal')
    assert not (tmp_path / 'x').exists()


@pytest.mark.parametrize('fmt', ['csv', 'json'])
def test_plot_command_from_plan_output(tmp_path, fmt):
    plan_file = tmp_path / f'plan.{fmt}'
    proc = run('plan', '--start', TABLE1_START, '--goal', TABLE1_GOAL, '--method', 'lerp',
               '--samples', '60', '--format', fmt, '-o', str(plan_file))
    assert proc.returncode == 0, proc.stderr
    proc = run('plot', str(plan_file), '-o', 'figs', cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [os.path.join('figs', name) for name in PLOTS]
    assert_pngs(tmp_path / 'figs', PLOTS)


def test_series_from_csv_and_json_match_the_plan(tmp_path):
    traj = ot.plan(TABLE1_START, TABLE1_GOAL, method='lerp', samples=200)
    (tmp_path / 'p.csv').write_text(traj.to_csv())
    (tmp_path / 'p.json').write_text(traj.to_json())
    from_csv = load_series(str(tmp_path / 'p.csv'))
    from_json = load_series(str(tmp_path / 'p.json'))
    for series in (from_csv, from_json):
        np.testing.assert_array_equal(series.t, traj.t)
        np.testing.assert_allclose(series.quaternions, traj.quaternions, atol=1e-15)
        np.testing.assert_array_equal(series.angular_velocity, traj.angular_velocity)
        np.testing.assert_array_equal(series.speed, traj.speed)
    # csv has no α: it is differenced, and the figure says so; json carries the analytic α.
    assert from_csv.alpha_note == DIFFERENCED_ALPHA and from_json.alpha_note is None
    np.testing.assert_array_equal(from_json.angular_acceleration, traj.angular_acceleration)
    np.testing.assert_allclose(from_csv.angular_acceleration, traj.angular_acceleration,
                               atol=0.02 * np.abs(traj.angular_acceleration).max())
    assert from_json.label == 'lerp linear'


@pytest.mark.parametrize('as_directory', [False, True])
def test_plot_from_a_bag(tmp_path, capsys, as_directory):
    traj = ot.plan(TABLE1_START, TABLE1_GOAL, method='lerp', duration=2.0, rate=100.0)
    bag_dir = tmp_path / 'run'
    bag_dir.mkdir()
    write_bag(str(bag_dir / 'run_0.mcap'), traj)
    source = str(bag_dir if as_directory else bag_dir / 'run_0.mcap')
    series = load_series(source)
    np.testing.assert_allclose(series.t, traj.t, atol=1e-9)
    signs = np.sign(np.einsum('ij,ij->i', series.quaternions, traj.quaternions))
    assert abs(signs.sum()) == len(signs)  # sign-continuous again
    np.testing.assert_allclose(series.quaternions * signs[:, None], traj.quaternions,
                               atol=1e-15)
    np.testing.assert_array_equal(series.angular_velocity, traj.angular_velocity)
    np.testing.assert_allclose(series.speed, chordal_v(traj.quaternions), rtol=1e-12)
    np.testing.assert_allclose(series.angular_acceleration, traj.angular_acceleration,
                               atol=0.02 * np.abs(traj.angular_acceleration).max())
    assert series.label == '/orient_traj/orientation'
    assert plot_command.main([source, '-o', str(tmp_path / 'figs')]) == 0
    assert capsys.readouterr().out.split() == [str(tmp_path / 'figs' / n) for n in PLOTS]
    assert_pngs(tmp_path / 'figs', PLOTS)


def test_bag_without_twists_differences_the_quaternions(tmp_path):
    traj = ot.plan(TABLE1_START, TABLE1_GOAL, method='lerp', samples=401)
    write_bag(str(tmp_path / 'b.mcap'), traj, twists=False)
    series = load_series(str(tmp_path / 'b.mcap'))
    assert series.alpha_note.startswith('no twists recorded')
    np.testing.assert_allclose(series.angular_velocity, traj.angular_velocity, atol=1e-3)


def test_truncated_bag_plots_what_is_readable_and_says_so(tmp_path, capsys):
    traj = ot.plan(TABLE1_START, TABLE1_GOAL, method='slerp', samples=50)
    write_bag(str(tmp_path / 'b.mcap'), traj)
    data = (tmp_path / 'b.mcap').read_bytes()
    # The summary lost (a killed writer): the one chunk before it is intact.
    (tmp_path / 'cut.mcap').write_bytes(data[:len(data) * 3 // 4])
    series = load_series(str(tmp_path / 'cut.mcap'))
    assert len(series.t) == 50 and series.label.endswith('(truncated recording)')
    assert 'is truncated' in capsys.readouterr().err
    # Cut inside the chunk: nothing readable is a bad input.
    (tmp_path / 'cut.mcap').write_bytes(data[:300])
    assert plot_command.main([str(tmp_path / 'cut.mcap'), '-o', str(tmp_path / 'f')]) == 2
    one_error_line(capsys.readouterr().err, 'cut.mcap', 'truncated')


def _plan_csv():
    return ot.plan(TABLE1_START, TABLE1_GOAL, method='lerp', samples=20).to_csv()


def _plan_json():
    return ot.plan(TABLE1_START, TABLE1_GOAL, method='lerp', samples=20).to_json()


def _with_unnormalized_row(text):
    lines = text.splitlines()
    values = lines[5].split(',')
    values[4] = '3.0'
    return '\n'.join(lines[:5] + [','.join(values)] + lines[6:]) + '\n'


def _json_without(key):
    record = json.loads(_plan_json())
    del record[key]
    return json.dumps(record)


@pytest.mark.parametrize('name, content, needles', [
    ('cut.csv', _plan_csv()[:-40], ['line 21', 'truncated']),
    ('cut.json', _plan_json()[:-300], ['not valid JSON']),
    ('empty.csv', '', ['is empty']),
    ('header.csv', 'a,b\n1,2\n', ['header t,qx']),
    ('words.csv', 't,qx,qy,qz,qw,wx,wy,wz,speed\n0,0,0,0,1,0,0,0,x\n', ['line 2', "'x'"]),
    ('norm.csv', _with_unnormalized_row(_plan_csv()), ['sample 4', 'norm']),
    ('one.csv', _plan_csv().splitlines()[0] + '\n' + _plan_csv().splitlines()[1] + '\n',
     ['at least 2 samples']),
    ('back.csv', 't,qx,qy,qz,qw,wx,wy,wz,speed\n0,0,0,0,1,0,0,0,0\n0,0,0,0,1,0,0,0,0\n',
     ['must increase']),
    ('nov.json', _json_without('angular_velocity'), ['missing angular_velocity']),
    ('list.json', '[1, 2]', ['expected an object']),
    ('binary.dat', b'\xff\xfe\x00garbage', ['not UTF-8']),
    ('fake.mcap', 'not an mcap at all', ['not an MCAP file']),
    ('missing.csv', None, ['cannot read']),
])
def test_bad_input_is_one_line_and_status_2(tmp_path, capsys, name, content, needles):
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    assert plot_command.main([str(path), '-o', str(tmp_path / 'figs')]) == 2
    captured = capsys.readouterr()
    assert captured.out == ''
    one_error_line(captured.err, 'orient-traj plot: error:', name, *needles)
    assert not (tmp_path / 'figs').exists()


def test_plot_command_bad_input_and_usage(tmp_path):
    path = tmp_path / 'cut.csv'
    path.write_text(_plan_csv()[:-40])
    proc = run('plot', str(path))
    assert proc.returncode == 2
    one_error_line(proc.stderr, 'cut.csv', 'truncated')
    proc = run('plot')
    assert proc.returncode == 2
    one_error_line(proc.stderr, 'BAG_OR_FILE')
