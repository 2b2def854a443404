"""Retargets of a run: written as metadata records, listed by info, marked by plot."""
from decimal import Decimal
import glob
import math
import os
import subprocess
import sys

from geometry_msgs.msg import QuaternionStamped, TwistStamped
from mcap.reader import make_reader
import numpy as np
from orient_traj import plot
from orient_traj.bag.info import info, MAX_RETARGET_ROWS
from orient_traj.bag.recorder import read_retargets, Recorder, retarget_record
from orient_traj.bag.writer import BagWriter
from orient_traj.cli import main as cli_main
from orient_traj.errors import OrientationError
from orient_traj.text import parse_orientation
import pytest
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from scipy.spatial.transform import Rotation

CLI = os.path.join(os.path.dirname(sys.executable), 'orient-traj')
T0 = 1_765_533_600_000_000_000
PERIOD_NS = 10_000_000  # 100 Hz
SAMPLES = 400
RATE = 0.5  # rad/s about z
QOS = QoSProfile(depth=10)
TOPICS = [('/orient_traj/orientation', 'geometry_msgs/msg/QuaternionStamped', QOS),
          ('/orient_traj/twist', 'geometry_msgs/msg/TwistStamped', QOS)]
PARAMETERS = {'method': 'slerp', 'profile': 'trapezoid', 'rate': 100.0}
RETARGETS = 12
# The sample each retarget starts at: 10 after 9 on the stream, so order matters.
RETARGET_SAMPLES = [25 * k for k in range(1, RETARGETS + 1)]


def _stamp(ns):
    msg = QuaternionStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10 ** 9)
    return msg.header


def _samples():
    """Yield a turn about z at RATE: orientation and twist per sample, stamped at 100 Hz."""
    for i in range(SAMPLES):
        ns = T0 + i * PERIOD_NS
        angle = RATE * i * PERIOD_NS / 1e9
        orientation = QuaternionStamped(header=_stamp(ns))
        orientation.quaternion.z, orientation.quaternion.w = (math.sin(angle / 2),
                                                              math.cos(angle / 2))
        twist = TwistStamped(header=_stamp(ns))
        twist.twist.angular.z = RATE
        yield ('/orient_traj/orientation', serialize_message(orientation), ns)
        yield ('/orient_traj/twist', serialize_message(twist), ns)


def _inputs(number, rng):
    """Draw the arguments of one retarget from `rng` (full-precision floats)."""
    sample = RETARGET_SAMPLES[number - 1]
    stamp_ns = T0 + sample * PERIOD_NS
    return {
        'source': 'goal' if number % 3 else 'start',
        'received_ns': stamp_ns - int(rng.integers(1, 5_000_000)), 'stamp_ns': stamp_ns,
        'sample': sample, 'latency_ms': float(rng.uniform(0.1, 5.0)),
        'waited_ms': float(rng.uniform(0.0, 200.0)) if number % 2 else 0.0,
        'orientation': Rotation.random(random_state=rng).as_quat(),
        'velocity': rng.normal(size=3), 'acceleration': rng.normal(size=3) * 10,
        'goal': Rotation.random(random_state=rng).as_quat(),
        'duration': float(rng.uniform(0.5, 4.0)), 'samples': int(rng.integers(50, 400))}


def _write(bag_dir, records):
    """Write the samples and then the metadata records `records` with the plain writer."""
    writer = BagWriter(bag_dir)
    for name, type_name, qos in TOPICS:
        writer.add_topic(name, type_name, qos)
    for topic, data, ns in _samples():
        writer.write(topic, data, ns)
    for name, record in records:
        writer.add_metadata(name, record)
    writer.close()
    assert writer.error is None
    return bag_dir


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Record a run with the Recorder and RETARGETS retargets; return it and their inputs."""
    rng = np.random.default_rng(11)
    inputs = {number: _inputs(number, rng) for number in range(1, RETARGETS + 1)}
    record_dir = str(tmp_path_factory.mktemp('runs'))
    with Recorder(record_dir, 'run', TOPICS, PARAMETERS, '0.1.0') as recorder:
        # Interleaved with the stream, as the node writes them, in the order they happen.
        pending = sorted(inputs.items(), key=lambda item: item[1]['stamp_ns'])
        for topic, data, ns in _samples():
            recorder.write(topic, data, ns)
            while pending and pending[0][1]['stamp_ns'] <= ns:
                number, kwargs = pending.pop(0)
                recorder.add_metadata(*retarget_record(number, **kwargs))
    assert recorder.error is None and not pending
    return recorder.path, inputs


@pytest.fixture(scope='module')
def plain(tmp_path_factory):
    """Write the same samples without any retarget."""
    return _write(str(tmp_path_factory.mktemp('plain') / 'plain'), [])


def _mcap_metadata(bag_dir):
    """Every metadata record of the bag's one file, as the mcap library reads it."""
    (path,) = glob.glob(os.path.join(bag_dir, '*.mcap'))
    with open(path, 'rb') as stream:
        records = list(make_reader(stream).iter_metadata())
    return {record.name: dict(record.metadata) for record in records}


def _floats(text):
    return [float(part) for part in text.split(', ')]


def test_records_read_back_by_mcap_with_exact_values(recorded):
    """Every retarget is its own record, values as written: floats exact, quaternions same."""
    bag, inputs = recorded
    metadata = _mcap_metadata(bag)
    names = sorted(name for name in metadata if name.startswith('orient_traj.retarget.'))
    assert len(names) == RETARGETS
    for number, kwargs in inputs.items():
        record = metadata[f'orient_traj.retarget.{number}']
        assert set(record) == {'number', 'source', 'received_ns', 'stamp_ns', 'sample',
                               'latency_ms', 'from_orientation', 'from_velocity',
                               'from_acceleration', 'goal', 'duration', 'samples',
                               'waited_ms'}
        assert record['waited_ms'] == f'{round(kwargs["waited_ms"], 3):.3f}'
        assert int(record['number']) == number and record['source'] == kwargs['source']
        for key in ('received_ns', 'stamp_ns', 'sample', 'samples'):
            assert int(record[key]) == kwargs[key], key
        assert record['latency_ms'] == f'{round(kwargs["latency_ms"], 3):.3f}'
        assert _floats(record['from_velocity']) == kwargs['velocity'].tolist()
        assert _floats(record['from_acceleration']) == kwargs['acceleration'].tolist()
        assert float(record['duration']) == kwargs['duration']
        for key, given in (('from_orientation', kwargs['orientation']),
                           ('goal', kwargs['goal'])):
            assert record[key].startswith('quaternion(')
            back = parse_orientation(record[key])
            # The same rotation, whichever sign of the quaternion.
            assert abs(np.dot(back, given)) == pytest.approx(1, abs=1e-15), key
    # The run's parameters record is still there, beside the retargets.
    assert metadata['orient_traj']['method'] == 'slerp'


def test_read_retargets_gives_back_what_was_written(recorded):
    bag, inputs = recorded
    found, problems = read_retargets(_mcap_metadata(bag))
    assert problems == [] and [item.number for item in found] == list(range(1, RETARGETS + 1))
    for item in found:
        kwargs = inputs[item.number]
        assert item.from_velocity == tuple(kwargs['velocity'].tolist())
        assert (item.stamp_ns, item.sample, item.source) == (
            kwargs['stamp_ns'], kwargs['sample'], kwargs['source'])


def test_goal_text_is_kept_as_given():
    name, record = retarget_record(
        3, source='start', received_ns=0, stamp_ns=1, sample=0, latency_ms=1e-4,
        orientation=[0, 0, 0, 1], velocity=[0, 0, 0], acceleration=[0, 0, 0],
        goal='rpy_deg(0, 0, 90)', duration=2, samples=1)
    assert name == 'orient_traj.retarget.3'
    assert record['goal'] == 'rpy_deg(0, 0, 90)' and record['latency_ms'] == '0.000'
    assert record['duration'] == '2.0' and record['from_orientation'] == 'quaternion(0, 0, 0, 1)'


GOOD = {'source': 'goal', 'received_ns': 5, 'stamp_ns': 7, 'sample': 3, 'latency_ms': 0.5,
        'orientation': [0, 0, 0, 1], 'velocity': [0, 0, 1], 'acceleration': [0, 0, 0],
        'goal': 'rpy(0, 0, 1)', 'duration': 1.5, 'samples': 10}


@pytest.mark.parametrize('key, value', [
    ('number', 0), ('number', 1.0), ('number', True), ('source', 'topic'),
    ('received_ns', -1), ('stamp_ns', 2.5), ('sample', None), ('samples', 0),
    ('latency_ms', math.nan), ('latency_ms', math.inf), ('latency_ms', '1'),
    ('duration', -1.0), ('duration', math.nan),
    ('orientation', [0, 0, 0, 2]), ('orientation', [0, 0, math.nan, 1]),
    ('orientation', [[0, 0, 0, 1]]), ('velocity', [0, 0, math.inf]),
    ('acceleration', [0, 0]), ('velocity', 'fast'), ('goal', 'rpy(0, 0)'),
    ('goal', [0, 0, 0, 0])])
def test_a_value_that_is_not_what_a_record_holds_is_refused_by_name(key, value):
    kwargs = dict(GOOD, number=1)
    kwargs[key] = value
    number = kwargs.pop('number')
    with pytest.raises(ValueError) as caught:
        retarget_record(number, **kwargs)
    assert isinstance(caught.value, OrientationError)
    message = str(caught.value)
    assert message.startswith(f'{key}: ') and '\n' not in message, message


def _retarget_rows(text):
    """Return the count, header and rows (split in cells) of info's retargets table."""
    lines = text.split('\n')
    start = next(i for i, line in enumerate(lines) if line.startswith('Retargets:'))
    count = int(lines[start].split(':')[1])
    rows = lines[start + 2:start + 2 + min(count, MAX_RETARGET_ROWS)]
    assert all(row.startswith('  ') for row in rows)
    return count, lines[start + 1].split(), [row.split(maxsplit=7) for row in rows]


def test_info_lists_every_retarget_in_numeric_order_with_its_time(recorded):
    """`orient-traj info` as run by a user: one table, times from the bag's first message."""
    bag, inputs = recorded
    done = subprocess.run([CLI, 'info', bag], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stderr == '', done.stderr
    assert 'Metadata orient_traj.retarget' not in done.stdout
    assert 'Metadata orient_traj:' in done.stdout and 'Warning' not in done.stdout
    count, header, rows = _retarget_rows(done.stdout)
    assert count == RETARGETS and len(rows) == RETARGETS and header[0] == '#'
    assert [int(row[0]) for row in rows] == list(range(1, RETARGETS + 1))
    for row in rows:
        kwargs = inputs[int(row[0])]
        # The first message of the bag is the first sample, at T0.
        assert Decimal(row[1]) == Decimal(kwargs['stamp_ns'] - T0) / 10 ** 9
        assert int(row[2]) == kwargs['sample'] and row[3] == kwargs['source']
        assert float(row[4]) == round(kwargs['latency_ms'], 3)
        assert float(row[5]) == round(kwargs['waited_ms'], 3)
        assert float(row[6]) == pytest.approx(np.linalg.norm(kwargs['velocity']), rel=1e-5)
        assert np.allclose(abs(parse_orientation(row[7]) @ kwargs['goal']), 1, atol=1e-15)


def test_info_of_a_bag_without_retargets_says_nothing_of_them(plain):
    text = info(plain)
    assert 'Retarget' not in text and 'retarget' not in text


MALFORMED = {
    'orient_traj.retarget.4': ('stamp_ns', lambda record: record.pop('stamp_ns')),
    'orient_traj.retarget.5': ('sample', lambda record: record.update(sample='many')),
    'orient_traj.retarget.6': ('latency_ms', lambda record: record.update(latency_ms='nan')),
    'orient_traj.retarget.7': ('number', lambda record: record.update(number='8')),
    'orient_traj.retarget.9': ('from_velocity',
                               lambda record: record.update(from_velocity='1, 2')),
    'orient_traj.retarget.x': ('name', lambda record: None),
    'orient_traj.retarget.010': ('name', lambda record: None),
}


def _good(number):
    return retarget_record(number, **dict(GOOD, stamp_ns=T0 + number * PERIOD_NS))


@pytest.fixture(scope='module')
def malformed(tmp_path_factory):
    records = [_good(number) for number in (1, 2, 3)]
    for name, (_, spoil) in MALFORMED.items():
        suffix = name.rsplit('.', 1)[1]
        record = _good(int(suffix) if suffix.isdigit() else 1)[1]
        spoil(record)
        records.append((name, record))
    return _write(str(tmp_path_factory.mktemp('malformed') / 'malformed'), records)


def test_a_malformed_record_is_one_warning_line_naming_it(malformed):
    done = subprocess.run([CLI, 'info', malformed], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and done.stderr == '', done.stderr
    assert 'Traceback' not in done.stdout
    warnings = [line for line in done.stdout.split('\n') if 'retarget not listed' in line]
    assert len(warnings) == len(MALFORMED)
    for name, (key, _) in MALFORMED.items():
        (line,) = [line for line in warnings if f'metadata {name}: ' in line]
        assert line.startswith('Warning: ') and f': {key}: ' in line, line
    count, _, rows = _retarget_rows(done.stdout)
    assert count == 3 and [row[0] for row in rows] == ['1', '2', '3']


def test_info_lists_at_most_its_rows_and_says_how_many_more(tmp_path):
    extra = 5
    count = MAX_RETARGET_ROWS + extra
    records = [_good(number) for number in range(1, count + 1)]
    text = info(_write(str(tmp_path / 'many'), records))
    total, _, rows = _retarget_rows(text)
    assert total == count and len(rows) == MAX_RETARGET_ROWS
    assert [int(row[0]) for row in rows] == list(range(1, MAX_RETARGET_ROWS + 1))
    assert f'  ... and {extra} more' in text.split('\n')


def _plotted(bag, out_dir, monkeypatch):
    """Run `orient-traj plot` on `bag`; return its exit status and the figures by file."""
    figures = {}
    save = plot._save

    def keep(fig, path):
        figures[os.path.basename(path)] = fig
        return save(fig, path)

    monkeypatch.setattr(plot, '_save', keep)
    status = cli_main(['plot', bag, '-o', str(out_dir)])
    return status, figures


def _marks(ax):
    """Return the retarget collections of a panel, the x of their lines, its legend labels."""
    marks = [c for c in ax.collections if c.get_label() == plot.RETARGET_LABEL]
    segments = [segment for c in marks for segment in c.get_segments()]
    assert all(segment[0, 0] == segment[1, 0] for segment in segments)
    xs = [segment[0, 0] for segment in segments]
    legend = ax.get_legend()
    labels = [text.get_text() for text in legend.get_texts()] if legend else []
    return len(marks), sorted(xs), labels


def test_plot_marks_each_retarget_on_the_speed_and_rate_panels(
        recorded, tmp_path, monkeypatch, capsys):
    bag, inputs = recorded
    status, figures = _plotted(bag, tmp_path, monkeypatch)
    assert status == 0, capsys.readouterr().err
    assert sorted(figures) == sorted(plot.PLOT_FILES)
    for name in plot.PLOT_FILES:
        with open(tmp_path / name, 'rb') as stream:
            assert stream.read(8) == b'\x89PNG\r\n\x1a\n'
    samples = sorted(kwargs['sample'] for kwargs in inputs.values())
    times = [sample * PERIOD_NS / 1e9 for sample in samples]
    (speed,) = figures['speed.png'].axes
    collections, xs, labels = _marks(speed)
    # The speed is drawn per sample: the line is at the sample the new plan starts at.
    assert collections == 1 and np.allclose(xs, samples, atol=1e-9)
    assert labels == ['retarget']
    rate_axes = [ax for ax in figures['rates.png'].axes if ax.get_legend() is not None]
    assert len(rate_axes) == 2  # ω and α
    for ax in rate_axes:
        collections, xs, labels = _marks(ax)
        assert collections == 1 and np.allclose(xs, times, rtol=0, atol=1e-12)
        assert labels.count('retarget') == 1 and len(labels) == 5
        # Vertical across the panel, whatever its y limits.
        (mark,) = [c for c in ax.collections if c.get_label() == plot.RETARGET_LABEL]
        assert {tuple(segment[:, 1]) for segment in mark.get_segments()} == {(0.0, 1.0)}
        assert mark.get_linestyle()[0][1] is not None  # dashed
    for name in ('sphere.png', 'frames.png'):
        assert not any(c.get_label() == plot.RETARGET_LABEL
                       for ax in figures[name].axes for c in ax.collections)


def test_plot_of_a_bag_without_retargets_draws_no_mark(plain, tmp_path, monkeypatch,
                                                       capsys):
    status, figures = _plotted(plain, tmp_path, monkeypatch)
    assert status == 0 and capsys.readouterr().err == ''
    (speed,) = figures['speed.png'].axes
    assert _marks(speed) == (0, [], [])
    for ax in figures['rates.png'].axes:
        if ax.get_legend() is not None:
            count, _, labels = _marks(ax)
            assert count == 0 and 'retarget' not in labels and len(labels) == 4


def test_plot_notes_a_malformed_record_and_marks_the_others(malformed, tmp_path,
                                                            monkeypatch, capsys):
    status, figures = _plotted(malformed, tmp_path, monkeypatch)
    err = capsys.readouterr().err.strip().split('\n')
    assert status == 0
    assert len(err) == len(MALFORMED) and all(
        line.startswith('orient-traj plot: note: ') and 'retarget not marked' in line
        for line in err)
    (speed,) = figures['speed.png'].axes
    _, xs, _ = _marks(speed)
    assert np.allclose(xs, [1, 2, 3])


def test_a_retarget_after_the_last_sample_is_listed_but_not_marked(tmp_path, monkeypatch,
                                                                   capsys):
    """A run cut short may record a retarget whose first sample never reached the bag."""
    late = SAMPLES + 5
    bag = _write(str(tmp_path / 'late'), [_good(1), _good(late)])
    count, _, rows = _retarget_rows(info(bag))
    assert count == 2 and [row[1] for row in rows] == ['0.010000000', f'{late / 100:.9f}']
    status, figures = _plotted(bag, tmp_path / 'figs', monkeypatch)
    err = capsys.readouterr().err.strip().split('\n')
    assert status == 0 and len(err) == 1 and '1 of 2 retargets lie outside' in err[0], err
    (speed,) = figures['speed.png'].axes
    assert _marks(speed)[:2] == (1, [1.0])


def test_plot_series_refuses_a_retarget_outside_the_series_before_any_figure(plain,
                                                                             tmp_path):
    from orient_traj.series import load_series

    series = load_series(plain)
    out = tmp_path / 'figs'
    for bad, said in (([series.t[-1] + 0.5], 'must lie within the series times'),
                      ([math.nan], 'must be finite'), ([[1.0]], 'must be a list of numbers'),
                      ([1j], 'must be a list of numbers')):
        with pytest.raises(OrientationError) as caught:
            plot.plot_series(series, str(out), retargets=bad)
        assert str(caught.value).startswith('retargets: ') and said in str(caught.value)
        assert not out.exists()
