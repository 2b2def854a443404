"""The `plot` and `compare` sub-commands: the paper's figures and metrics from plans and bags."""
import collections
import json
import math
import os
import re
import stat
import struct
import sys

import numpy as np

from orient_traj import plot
from orient_traj.cli import OneLineParser
from orient_traj.errors import fail, OrientationError
from orient_traj.rotations.quaternion import (
    quaternion_conjugate, quaternion_multiply, sign_continuous)
from orient_traj.timing import PROFILES
from orient_traj.trajectory import chordal_speed, CSV_COLUMNS, METHODS, plan, sample_times

USAGE_ERROR = 2
MCAP_MAGIC = b'\x89MCAP0\r\n'
METRIC_COLUMNS = ('method', 'path_angle', 'speed_spread', 'max_angular_velocity',
                  'max_angular_acceleration', 'orthonormality_defect')
METRIC_UNITS = {'path_angle': 'rad', 'speed_spread': 'max/min of V over interior samples',
                'max_angular_velocity': 'rad/s', 'max_angular_acceleration': 'rad/s²',
                'orthonormality_defect': '‖MᵀM − I‖ (Frobenius) of the raw lin_matrix M'}
DIFFERENCED_ALPHA = 'α by differencing ω over t (numpy.gradient), not analytic'
QUATERNION_NORM_TOLERANCE = 1e-2
ORIENTATION_TYPE = 'geometry_msgs/msg/QuaternionStamped'
TWIST_TYPE = 'geometry_msgs/msg/TwistStamped'
PLOT_FILES = ('sphere.png', 'speed.png', 'rates.png', 'frames.png')
# What plot reads before it parses: a plan file's bytes (a `plan` csv of about 350,000 samples,
# a json of about 240,000; parsing takes about ten times the file in memory), the nesting of a
# plan json (its own is 3 deep), the characters of one number or csv value (a plan writes at
# most 24), and the samples drawn from a bag.
MAX_PLAN_BYTES = 64 * 1024 * 1024
MAX_JSON_DEPTH = 16
MAX_NUMBER_CHARS = 100
MAX_PLOT_SAMPLES = 500_000
# compare plans and draws every method: the samples of each.
MAX_COMPARE_SAMPLES = 100_000
# Topic and file names in titles, notes and errors: at most this many characters each.
MAX_SHOWN_NAME = 100
MAX_SHOWN_TOPICS = 10
_JSON_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)
# Per byte of a plan file, read a chunk at a time: the change of nesting of a json (strings
# removed), whether it can be part of a json number, whether it is part of a csv value.
_NESTING = np.zeros(256, np.int8)
_NESTING[list(b'[{')] = 1
_NESTING[list(b']}')] = -1
_NUMBER_BYTE = np.zeros(256, bool)
_NUMBER_BYTE[list(b'0123456789+-.eE')] = True
_CSV_VALUE_BYTE = np.ones(256, bool)
_CSV_VALUE_BYTE[list(b',\r\n')] = False
_CHUNK = 1 << 20

#: What ``plot`` draws: arrays as :class:`~orient_traj.trajectory.Trajectory` names them,
#: a label for the titles and how α was obtained (None: analytic).
Series = collections.namedtuple(
    'Series', 't quaternions angular_velocity angular_acceleration speed label alpha_note')


def _bad(source, rule):
    raise OrientationError(f'{source}: {rule}')


def shown_name(name):
    """
    Return a name from a file (a topic, a file name) as it may be shown: printable, short.

    Characters that are not printable (newlines among them) become ``?``, and a name longer
    than ``MAX_SHOWN_NAME`` is cut with ``…``, so that titles and one-line errors stay so.
    """
    text = ''.join(c if c.isprintable() else '?' for c in str(name)[:MAX_SHOWN_NAME + 1])
    return text if len(text) <= MAX_SHOWN_NAME else text[:MAX_SHOWN_NAME - 1] + '…'


def _shown_list(names):
    names = list(names)
    shown = ', '.join(shown_name(n) for n in names[:MAX_SHOWN_TOPICS])
    more = len(names) - MAX_SHOWN_TOPICS
    return shown + (f' and {more} more' if more > 0 else '')


def _finite_derived(source, name, values, how):
    """Refuse a differenced array that overflowed (steps of t too small for the values)."""
    bad = np.flatnonzero(~np.isfinite(values.reshape(len(values), -1)).all(axis=1))
    if bad.size:
        _bad(source, f'{name} by {how} must be finite, sample {bad[0]} is not (steps of t too '
             'small for the values)')
    return values


def _check_series(source, t, quaternions, omega, alpha, speed):
    """Validate loaded arrays (shapes, finiteness, times, unit quaternions); return them."""
    n = len(t)
    if n < 2:
        _bad(source, f'needs at least 2 samples, got {n}')
    for name, array, width in (('quaternions', quaternions, 4), ('angular_velocity', omega, 3),
                               ('angular_acceleration', alpha, 3), ('speed', speed, None)):
        if array is None:
            continue
        expected = (n,) if width is None else (n, width)
        if array.shape != expected:
            _bad(source, f'{name} must have shape {expected} like t, got {array.shape}')
        bad = np.flatnonzero(~np.isfinite(array.reshape(n, -1)).all(axis=1))
        if bad.size:
            _bad(source, f'{name} must be finite, sample {bad[0]} is not')
    if not np.isfinite(t).all():
        _bad(source, f't must be finite, sample {np.flatnonzero(~np.isfinite(t))[0]} is not')
    steps = np.diff(t)
    if (steps <= 0).any():
        i = int(np.flatnonzero(steps <= 0)[0])
        _bad(source, f't must increase from sample to sample, sample {i + 1} has '
             f't = {t[i + 1]!r} after {t[i]!r}')
    norms = np.linalg.norm(quaternions, axis=1)
    off = np.abs(norms - 1)
    if (off > QUATERNION_NORM_TOLERANCE).any():
        i = int(np.argmax(off))
        _bad(source, f'quaternions must be unit (norm within {QUATERNION_NORM_TOLERANCE:g} '
             f'of 1), sample {i} has norm {norms[i]:.6g}')
    return quaternions / norms[:, None]


def _load_csv(source, text):
    expected = ','.join(CSV_COLUMNS)
    first = text[:200].splitlines()[:1] or ['']
    if first[0].strip().replace(' ', '') != expected:
        _bad(source, f'not a plan csv: line 1 must be the header {expected}, '
             f'got {first[0][:60]!r}')
    data = text.encode('utf-8')
    long_value = _long_run(data, _CSV_VALUE_BYTE, MAX_NUMBER_CHARS)
    if long_value is not None:
        line = data.count(b'\n', 0, long_value) + 1
        _bad(source, f'line {line}: a value must be at most {MAX_NUMBER_CHARS} characters, got '
             'a longer one')
    lines = text.splitlines()
    numbered = [(n, line) for n, line in enumerate(lines[1:], start=2) if line.strip()]
    rows = [line.split(',') for _, line in numbered]
    for (n, line), row in zip(numbered, rows):
        if len(row) != len(CSV_COLUMNS):
            _bad(source, f'line {n}: expected {len(CSV_COLUMNS)} comma-separated values, got '
                 f'{len(row)}' + (' (the file is truncated)' if n == len(lines) else ''))
    try:
        data = np.array(rows, dtype=float).reshape(-1, len(CSV_COLUMNS))
    except ValueError:
        for (n, _), row in zip(numbered, rows):
            for value in row:
                try:
                    float(value)
                except ValueError:
                    _bad(source, f'line {n}: expected numbers, got {value.strip()[:30]!r}')
        raise
    t, omega = data[:, 0], data[:, 5:8]
    q = _check_series(source, t, data[:, 1:5], omega, None, data[:, 8])
    alpha = _finite_derived(source, 'angular_acceleration', _derivative(omega, t),
                            'differencing angular_velocity over t')
    return Series(t, q, omega, alpha, data[:, 8],
                  f'plan csv {shown_name(os.path.basename(source))}', DIFFERENCED_ALPHA)


def _long_run(data, member, limit):
    """Return an offset in the first run of over ``limit`` bytes that are ``member``, or None."""
    run = 0
    for start in range(0, len(data), _CHUNK):
        chunk = np.frombuffer(data, np.uint8, min(_CHUNK, len(data) - start), start)
        breaks = np.flatnonzero(~member[chunk])
        if breaks.size == 0:
            run += len(chunk)
        else:
            if run + breaks[0] > limit:
                return start
            gaps = np.diff(breaks) - 1
            if gaps.size and gaps.max() > limit:
                return start + int(breaks[np.argmax(gaps > limit)]) + 1
            run = len(chunk) - int(breaks[-1]) - 1
        if run > limit:
            return start + len(chunk) - 1
    return None


def _check_json_shape(source, text):
    """Refuse nesting deeper than MAX_JSON_DEPTH and overlong numbers, before parsing."""
    # Strings may hold brackets and digits: without them, every bracket is structure.
    data = _JSON_STRING.sub('""', text).encode('utf-8')
    depth = 0
    for start in range(0, len(data), _CHUNK):
        chunk = np.frombuffer(data, np.uint8, min(_CHUNK, len(data) - start), start)
        levels = depth + np.cumsum(_NESTING[chunk], dtype=np.int64)
        if levels.max() > MAX_JSON_DEPTH:
            _bad(source, f'not a plan json: nesting must be at most {MAX_JSON_DEPTH} deep, '
                 f'got at least {int(levels.max())}')
        depth = int(levels[-1])
    if _long_run(data, _NUMBER_BYTE, MAX_NUMBER_CHARS) is not None:
        _bad(source, f'not a plan json: a number must be at most {MAX_NUMBER_CHARS} '
             'characters, got a longer one')


def _known(value, names):
    """Return ``value`` if it is one of ``names`` (a known method or profile), else None."""
    return value if isinstance(value, str) and value in names else None


def _load_json(source, text):
    _check_json_shape(source, text)
    try:
        record = json.loads(text)
    except json.JSONDecodeError as err:
        _bad(source, f'not valid JSON (truncated?): {err.msg} at line {err.lineno} column '
             f'{err.colno}')
    if not isinstance(record, dict):
        _bad(source, f'not a plan json: expected an object, got {type(record).__name__}')
    missing = [k for k in ('t', 'quaternions', 'angular_velocity', 'speed') if k not in record]
    if missing:
        _bad(source, f'not a plan json: missing {", ".join(missing)}')
    arrays = {}
    for key in ('t', 'quaternions', 'angular_velocity', 'angular_acceleration', 'speed'):
        if key not in record:
            continue
        try:
            arrays[key] = np.array(record[key], dtype=float)
        except (TypeError, ValueError):
            _bad(source, f'{key} must be a list of numbers (or of rows of numbers)')
    t = arrays['t']
    if t.ndim != 1:
        _bad(source, f't must be a list of numbers, got shape {t.shape}')
    alpha = arrays.get('angular_acceleration')
    q = _check_series(source, t, arrays['quaternions'], arrays['angular_velocity'], alpha,
                      arrays['speed'])
    note = None
    if alpha is None:
        alpha = _finite_derived(source, 'angular_acceleration',
                                _derivative(arrays['angular_velocity'], t),
                                'differencing angular_velocity over t')
        note = DIFFERENCED_ALPHA
    return Series(t, q, arrays['angular_velocity'], alpha, arrays['speed'],
                  _label(record) or f'plan json {shown_name(os.path.basename(source))}', note)


def _label(record):
    """Return 'method profile' of a plan file or bag, each only if it is a known name."""
    if not isinstance(record, dict):
        return ''
    names = (_known(record.get('method'), METHODS), _known(record.get('profile'), PROFILES))
    return ' '.join(name for name in names if name)


def _pick_topic(source, topics, suffix, type_name):
    names = [name for name, info in topics.items()
             if name.endswith(suffix) and info.type == type_name]
    if len(names) > 1:
        print(f'orient-traj plot: note: {source}: several {suffix} topics, plotting '
              f'{shown_name(names[0])} (others: {_shown_list(names[1:])})', file=sys.stderr)
    return names[0] if names else None


def _derivative(values, t):
    """Differentiate samples over t: central differences, second order at the ends too."""
    # An overflow is refused by the caller, by name: no numpy warning on the way.
    with np.errstate(over='ignore', invalid='ignore', divide='ignore'):
        return np.gradient(values, t, axis=0, edge_order=2 if len(t) > 2 else 1)


def _omega_from_quaternions(t, q):
    """Return ω = 2·q̇·q* in the parent frame, q̇ by differencing (a bag without twists)."""
    dq = _derivative(q, t)
    return 2 * quaternion_multiply(dq, quaternion_conjugate(q))[:, :3]


def _load_bag(source):
    from mcap.exceptions import McapError

    from orient_traj.bag.reader import BagReader
    reader = BagReader(source)
    cut = ' (the recording is truncated)' if reader.truncated else ''
    orientation = _pick_topic(source, reader.topics, '/orientation', ORIENTATION_TYPE)
    if orientation is None:
        found = _shown_list(f'{n} ({i.type})' for n, i in reader.topics.items()) or 'none'
        _bad(source, f'no topic ending in /orientation of type {ORIENTATION_TYPE}; topics: '
             f'{found}{cut}')
    twist = _pick_topic(source, reader.topics, '/twist', TWIST_TYPE)

    from geometry_msgs.msg import QuaternionStamped, TwistStamped
    from rclpy.serialization import deserialize_message
    stamps, quats, omega_at = [], [], {}
    try:
        for message in reader.messages([orientation] + ([twist] if twist else [])):
            is_twist = message.topic == twist
            try:
                msg = deserialize_message(message.data,
                                          TwistStamped if is_twist else QuaternionStamped)
            except RuntimeError as err:
                _bad(source, f'{shown_name(message.topic)}: a message at log time '
                     f'{message.log_time} ns does not deserialize as '
                     f'{shown_name(message.type)}: {str(err).split(",")[0]}')
            ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if is_twist:
                omega_at[ns] = (msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z)
            else:
                if len(stamps) == MAX_PLOT_SAMPLES:
                    _bad(source, f'{shown_name(orientation)}: plot draws at most '
                         f'{MAX_PLOT_SAMPLES} samples, the bag has more')
                stamps.append(ns)
                quats.append((msg.quaternion.x, msg.quaternion.y, msg.quaternion.z,
                              msg.quaternion.w))
    except OrientationError:
        raise
    except (McapError, EOFError, ValueError, struct.error) as err:
        _bad(source, f'unreadable messages ({type(err).__name__}: {err})')
    if len(stamps) < 2:
        _bad(source, f'{shown_name(orientation)}: needs at least 2 messages, got '
             f'{len(stamps)}{cut}')
    order = np.argsort(stamps, kind='stable')
    stamps = np.array(stamps, dtype=np.int64)[order]
    q = np.array(quats, dtype=float)[order]
    # A run cut short may have an orientation without its twist: plot the common samples.
    both = np.array([ns in omega_at for ns in stamps.tolist()])
    omega = omega_note = None
    if both.sum() >= 2:
        stamps, q = stamps[both], q[both]
        omega = np.array([omega_at[ns] for ns in stamps.tolist()], dtype=float)
    t = (stamps - stamps[0]) / 1e9
    q = _check_series(source, t, q, omega, None, None)
    q = sign_continuous(q)
    if omega is None:
        omega = _finite_derived(source, 'angular_velocity', _omega_from_quaternions(t, q),
                                'differencing the quaternions over t')
        omega_note = 'no twists recorded: ω from differencing the quaternions'
    alpha = _finite_derived(source, 'angular_acceleration', _derivative(omega, t),
                            'differencing angular_velocity over t')
    metadata = reader.metadata if isinstance(reader.metadata, dict) else {}
    label = _label(metadata.get('orient_traj'))
    topic = shown_name(orientation)
    label = f'{label} — {topic}' if label else topic
    if reader.truncated:
        label += ' (truncated recording)'
        print(f'orient-traj plot: note: {source} is truncated (a killed run?): plotting the '
              f'{len(t)} samples readable up to its last complete chunk', file=sys.stderr)
    note = DIFFERENCED_ALPHA if omega_note is None else f'{omega_note}; {DIFFERENCED_ALPHA}'
    return Series(t, q, omega, alpha, chordal_speed(q), label, note)


def _file_kind(mode):
    kinds = ((stat.S_ISFIFO, 'a FIFO'), (stat.S_ISCHR, 'a character device'),
             (stat.S_ISBLK, 'a block device'), (stat.S_ISSOCK, 'a socket'))
    return next((name for test, name in kinds if test(mode)), 'not a regular file')


def load_series(source):
    """
    Read what ``plot`` draws from a ``plan`` csv/json file, a bag directory or an .mcap file.

    Parameters
    ----------
    source : str
        The path.

    Returns
    -------
    Series
        t (s), quaternions (x, y, z, w), ω (rad/s), α (rad/s²), V, a label, and a note
        saying how α was obtained if it was not analytic.

    Raises
    ------
    OrientationError
        A one-line message naming ``source`` and what is wrong with it: also a source that
        is neither a regular file nor a directory (a FIFO, a device), a plan file of more
        than ``MAX_PLAN_BYTES``, a plan json nested deeper than ``MAX_JSON_DEPTH`` or with a
        number longer than ``MAX_NUMBER_CHARS``, a bag of more than ``MAX_PLOT_SAMPLES``.

    """
    try:
        # Non-blocking: a FIFO opens at once instead of waiting for a writer, and is refused.
        fd = os.open(source, os.O_RDONLY | os.O_NONBLOCK | getattr(os, 'O_CLOEXEC', 0))
    except OSError as err:
        _bad(source, f'cannot read: {err.strerror or err}')
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        if stat.S_ISDIR(mode):
            return _load_bag(source)
        _bad(source, f'must be a regular file or a bag directory, got {_file_kind(mode)}')
    with os.fdopen(fd, 'rb') as stream:
        try:
            data = stream.read(len(MCAP_MAGIC))
            if not data.startswith(MCAP_MAGIC) and not source.endswith('.mcap'):
                size = os.fstat(fd).st_size
                if size > MAX_PLAN_BYTES:
                    _bad(source, f'a plan file must be at most {MAX_PLAN_BYTES} bytes, got '
                         f'{size}')
                data += stream.read(MAX_PLAN_BYTES + 1 - len(data))
        except OSError as err:
            _bad(source, f'cannot read: {err.strerror or err}')
    if data.startswith(MCAP_MAGIC) or source.endswith('.mcap'):
        return _load_bag(source)
    if len(data) > MAX_PLAN_BYTES:
        _bad(source, f'a plan file must be at most {MAX_PLAN_BYTES} bytes, it grew past that')
    if not data.strip():
        _bad(source, 'is empty: expected a plan csv or json, a bag directory or an .mcap file')
    try:
        text = data.decode('utf-8')
    except UnicodeDecodeError as err:
        _bad(source, f'not a plan csv or json: not UTF-8 text (byte {err.start})')
    if text.lstrip().startswith(('{', '[')):
        return _load_json(source, text)
    return _load_csv(source, text)


def plot_series(series, output_dir):
    """
    Write the figures of one trajectory into ``output_dir``.

    Parameters
    ----------
    series : Series
        What to draw (see :func:`load_series`).
    output_dir : str
        Created if needed.

    Returns
    -------
    list of str
        The PNG paths: sphere trace, speed V, ω and α, moving frame.

    Raises
    ------
    OrientationError
        An array that cannot be drawn (checked before the first figure is written).

    """
    # Every array checked before the first figure: a bad one leaves no figures behind.
    plot.check_arrays(series.t, series.quaternions, series.angular_velocity,
                      series.angular_acceleration, series.speed)
    os.makedirs(output_dir, exist_ok=True)
    paths = [os.path.join(output_dir, name) for name in PLOT_FILES]
    label = series.label
    plot.sphere_trace(series.quaternions, paths[0], title=f'Unit-sphere trace: {label}')
    plot.speed_profile(series.speed, paths[1], title=f'Speed V per sample: {label}')
    plot.angular_rates(series.t, series.angular_velocity, series.angular_acceleration,
                       paths[2], title=f'Angular velocity and acceleration: {label}',
                       alpha_note=series.alpha_note)
    plot.moving_frame(series.t, series.quaternions, paths[3], title=f'Moving frame: {label}')
    return paths


def plot_main(argv=None):
    """
    Run ``orient-traj plot BAG_OR_FILE [-o DIR]``; return the exit status.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``plot`` (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0, 2 for bad input (one line on stderr), 1 if the figures cannot be written.

    """
    parser = OneLineParser(prog='orient-traj plot', description="The paper's figures (unit-sphere "
                           'trace, speed V, ω and α, moving frame) from a recorded bag or from a '
                           '`plan --format csv|json` file.')
    parser.add_argument('source', metavar='BAG_OR_FILE',
                        help='bag directory, .mcap file, or plan csv/json file')
    parser.add_argument('-o', '--output', metavar='DIR', default='plots',
                        help='where the PNG files go (default: plots)')
    args = parser.parse_args(sys.argv[1:] if argv is None else list(argv))
    try:
        series = load_series(args.source)
    except OrientationError as err:
        print(f'orient-traj plot: error: {err}', file=sys.stderr)
        return USAGE_ERROR
    if os.path.exists(args.output) and not os.path.isdir(args.output):
        print(f'orient-traj plot: error: cannot write the figures to {args.output}: it exists '
              'and is not a directory', file=sys.stderr)
        return 1
    try:
        paths = plot_series(series, args.output)
    except OrientationError as err:
        print(f'orient-traj plot: error: {err}', file=sys.stderr)
        return USAGE_ERROR
    except OSError as err:
        print(f'orient-traj plot: error: cannot write the figures to {args.output}: '
              f'{err.strerror or err}', file=sys.stderr)
        return 1
    print('\n'.join(paths))
    return 0


def metrics_row(method, trajectory):
    """Return one row of the metrics table: ``method`` and the five metrics of ``trajectory``."""
    return {'method': method,
            **{name: float(trajectory.metrics[name]) for name in METRIC_COLUMNS[1:]}}


def _number(value):
    return 'inf' if math.isinf(value) else f'{value:.6g}'


def markdown_table(rows):
    """Format metrics rows as a Markdown table with the columns of ``METRIC_COLUMNS``."""
    lines = ['| ' + ' | '.join(METRIC_COLUMNS) + ' |',
             '|' + '|'.join([' --- '] + [' ---: '] * (len(METRIC_COLUMNS) - 1)) + '|']
    for row in rows:
        cells = [row['method']] + [_number(row[name]) for name in METRIC_COLUMNS[1:]]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def _csv_table(rows):
    lines = [','.join(METRIC_COLUMNS)]
    lines += [','.join([row['method']] + [repr(row[name]) for name in METRIC_COLUMNS[1:]])
              for row in rows]
    return '\n'.join(lines) + '\n'


def _case_text(start, goal, trajectory, plan_kwargs):
    via = plan_kwargs.get('waypoints') or ()
    parts = [f'start {start}'] + [f'via {w}' for w in via] + [f'goal {goal}']
    return (' → '.join(str(p) for p in parts) + f'; {len(trajectory)} samples over '
            f'{trajectory.duration:g} s, profile {trajectory.profile}')


def compare_case(start, goal, output_dir, *, progress=None, **plan_kwargs):
    """
    Plan every method of ``METHODS`` on one case; write figures and the metrics table.

    Parameters
    ----------
    start, goal : str or array_like, shape (4,)
        As for :func:`orient_traj.plan`.
    output_dir : str
        Created if needed; receives ``compare.png`` (sphere traces and V side by side),
        ``angular_rates.png`` (|ω| and |α| over time), ``metrics.md`` and ``metrics.csv``.
    progress : callable, optional, keyword-only
        Called with a short line (``'planned lerp (3/5)'``) as the work goes on.
    **plan_kwargs
        Keyword arguments of :func:`orient_traj.plan` other than ``method``; without
        ``samples``, ``duration`` and ``rate``: 100 samples.

    Returns
    -------
    dict
        ``trajectories`` (method → Trajectory), ``rows`` (list of metric dicts, one per
        method, keys ``METRIC_COLUMNS``), ``table`` (the Markdown table) and ``files``
        (file name → path: ``compare.png``, ``angular_rates.png``, ``metrics.md``,
        ``metrics.csv``).

    Raises
    ------
    OrientationError
        Bad start, goal or options (from :func:`orient_traj.plan`), or more than
        ``MAX_COMPARE_SAMPLES`` samples per method (refused before planning).
    OSError
        ``output_dir`` exists and is not a directory, or a file cannot be written.

    """
    say = progress or (lambda line: None)
    if all(plan_kwargs.get(k) is None for k in ('samples', 'duration', 'rate')):
        plan_kwargs['samples'] = 100
    try:
        count = len(sample_times(plan_kwargs.get('samples'), plan_kwargs.get('duration'),
                                 plan_kwargs.get('rate'))[0])
    except OrientationError:
        count = 0  # plan says what is wrong, in its order
    if count > MAX_COMPARE_SAMPLES:
        fail('samples', f'compare draws every method, so at most {MAX_COMPARE_SAMPLES} '
             'samples each', str(count))
    if os.path.exists(output_dir) and not os.path.isdir(output_dir):
        raise FileExistsError(f'{output_dir}: exists and is not a directory')
    trajectories = {}
    for n, method in enumerate(METHODS, start=1):
        trajectories[method] = plan(start, goal, method=method, **plan_kwargs)
        # Said after the work, so that bad input fails before any progress line.
        say(f'planned {method} ({n}/{len(METHODS)})')
    rows = [metrics_row(method, traj) for method, traj in trajectories.items()]
    table = markdown_table(rows)
    case = _case_text(start, goal, trajectories[METHODS[0]], plan_kwargs)

    os.makedirs(output_dir, exist_ok=True)
    files = {name: os.path.join(output_dir, name) for name in
             ('compare.png', 'angular_rates.png', 'metrics.md', 'metrics.csv')}
    names = list(trajectories)
    trajs = list(trajectories.values())
    say('drawing compare.png')
    plot.compare_traces(names, [tr.quaternions for tr in trajs], [tr.speed for tr in trajs],
                        files['compare.png'], title=f'Methods compared\n{case}')
    say('drawing angular_rates.png')
    plot.compare_rates(names, [tr.t for tr in trajs], [tr.angular_velocity for tr in trajs],
                       files['angular_rates.png'],
                       angular_accelerations=[tr.angular_acceleration for tr in trajs],
                       title=f'|ω| and |α| (parent frame, analytic)\n{case}')
    units = '\n'.join(f'- `{name}`: {unit}' for name, unit in METRIC_UNITS.items())
    with open(files['metrics.md'], 'w', encoding='utf-8') as stream:
        stream.write(f'# orient-traj compare\n\n{case}\n\n{table}\n\nUnits:\n{units}\n')
    with open(files['metrics.csv'], 'w', encoding='utf-8') as stream:
        stream.write(_csv_table(rows))
    return {'trajectories': trajectories, 'rows': rows, 'table': table, 'files': files}


def compare_main(args):
    """
    Run ``orient-traj compare`` on parsed arguments; print the table and the file paths.

    Parameters
    ----------
    args : argparse.Namespace
        From ``orient_traj.cli`` (``start``, ``goal``, ``output`` and the plan options).

    Returns
    -------
    int
        0. Bad input raises :class:`~orient_traj.errors.OrientationError` (cli reports it).

    """
    from orient_traj.cli import plan_options

    def progress(line):
        print(f'orient-traj compare: {line}', file=sys.stderr, flush=True)

    result = compare_case(args.start, args.goal, args.output, progress=progress,
                          **plan_options(args))
    print(result['table'])
    print()
    print('\n'.join(f'wrote {path}' for path in result['files'].values()))
    return 0
