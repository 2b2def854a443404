"""
A plan file or a recorded bag read into arrays: what ``plot`` draws, checked before it is.

:func:`load_series` reads a ``plan --format csv|json`` file, a bag directory or an ``.mcap``
file into a :data:`Series`, refusing in one line (an
:class:`~orient_traj.errors.OrientationError` naming the source) anything it cannot draw.
"""
import collections
import json
import os
import re
import stat
import struct
import sys

from mcap.exceptions import McapError
import numpy as np
from orient_traj.bag.decode import ORIENTATION_TYPE, stamped_values, TWIST_TYPE, Undecodable
from orient_traj.bag.reader import BagReader, MAGIC
from orient_traj.errors import (
    brief, fail, OrientationError, printable, real_array, shown_path)
from orient_traj.rotations.kinds import QUATERNION_NORM_LIMIT
from orient_traj.rotations.quaternion import (
    quaternion_conjugate, quaternion_multiply, sign_continuous)
from orient_traj.summary import chordal_speed
from orient_traj.timing import PROFILES
from orient_traj.trajectory import CSV_COLUMNS, METHODS

DIFFERENCED_ALPHA = 'α by differencing ω over t (numpy.gradient), not analytic'
# What plot reads before it parses: a plan file's bytes (a `plan` csv of about 350,000 samples,
# a json of about 200,000; parsing takes about ten times the file in memory), the nesting of a
# plan json (its own is 3 deep), the characters of one number or csv value (a plan writes at
# most 24), and the samples drawn from a bag or a csv (whose short rows would take dozens of
# times the file).
MAX_PLAN_BYTES = 64 * 1024 * 1024
MAX_JSON_DEPTH = 16
MAX_NUMBER_CHARS = 100
MAX_PLOT_SAMPLES = 500_000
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
#: a label for the titles, how α was obtained (None: analytic) and the analytic jerk where
#: the source carries it (a plan json; None otherwise: it is not differenced).
Series = collections.namedtuple(
    'Series',
    't quaternions angular_velocity angular_acceleration speed label alpha_note angular_jerk',
    defaults=(None,))


def _bad(source, rule):
    raise OrientationError(f'{shown_path(source)}: {rule}')


def shown_name(name):
    """
    Return a name from a file (a topic, a file name) as it may be shown: printable, short.

    Characters that are not printable (newlines among them) are escaped as everywhere else
    (:func:`orient_traj.errors.printable`), and a name longer than ``MAX_SHOWN_NAME`` is cut
    with ``…``, so that titles and one-line errors stay so.
    """
    text = printable(str(name)[:MAX_SHOWN_NAME + 1])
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


def _check_series(source, t, quaternions, omega, alpha, speed, jerk=None):
    """Validate loaded arrays (shapes, finiteness, times, unit quaternions); return them."""
    n = len(t)
    if n < 2:
        _bad(source, f'needs at least 2 samples, got {n}')
    for name, array, width in (('quaternions', quaternions, 4), ('angular_velocity', omega, 3),
                               ('angular_acceleration', alpha, 3), ('speed', speed, None),
                               ('angular_jerk', jerk, 3)):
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
    with np.errstate(over='ignore'):
        steps = np.diff(t)
    if (steps <= 0).any():
        i = int(np.flatnonzero(steps <= 0)[0])
        _bad(source, f't must increase from sample to sample, sample {i + 1} has '
             f't = {float(t[i + 1])!r} after {float(t[i])!r}')
    if not np.isfinite(steps).all():
        # Times near ±1.8e308 whose step overflows: no axis can be drawn over them.
        i = int(np.flatnonzero(~np.isfinite(steps))[0])
        _bad(source, f't must step by finite amounts, sample {i + 1} has t = '
             f'{float(t[i + 1])!r} after {float(t[i])!r}')
    norms = np.linalg.norm(quaternions, axis=1)
    off = np.abs(norms - 1)
    if (off > QUATERNION_NORM_LIMIT).any():
        i = int(np.argmax(off))
        _bad(source, f'quaternions must be unit (norm within {QUATERNION_NORM_LIMIT:g} '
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
    # Bounded before the lines are split: short rows would take dozens of times the file.
    after_header = data.count(b'\n') - 1
    if after_header > MAX_PLOT_SAMPLES:
        _bad(source, f'a plan csv must have at most {MAX_PLOT_SAMPLES} samples, got '
             f'{after_header} lines of them')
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
    for key in ('t', 'quaternions', 'angular_velocity', 'angular_acceleration', 'speed',
                'angular_jerk'):
        if key not in record:
            continue
        try:
            # Numbers only: no text of digits, no booleans (real_array).
            arrays[key] = real_array(record[key], key, 'must be numbers')
        except OrientationError:
            _bad(source, f'{key} must be a list of numbers (or of rows of numbers)')
    t = arrays['t']
    if t.ndim != 1:
        _bad(source, f't must be a list of numbers, got shape {t.shape}')
    alpha = arrays.get('angular_acceleration')
    jerk = arrays.get('angular_jerk')
    q = _check_series(source, t, arrays['quaternions'], arrays['angular_velocity'], alpha,
                      arrays['speed'], jerk)
    note = None
    if alpha is None:
        alpha = _finite_derived(source, 'angular_acceleration',
                                _derivative(arrays['angular_velocity'], t),
                                'differencing angular_velocity over t')
        note = DIFFERENCED_ALPHA
    return Series(t, q, arrays['angular_velocity'], alpha, arrays['speed'],
                  _label(record) or f'plan json {shown_name(os.path.basename(source))}', note,
                  jerk)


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
    reader = BagReader(source)
    cut = ' (the recording is truncated)' if reader.truncated else ''
    orientation = _pick_topic(source, reader.topics, '/orientation', ORIENTATION_TYPE)
    if orientation is None:
        found = _shown_list(f'{n} ({i.type})' for n, i in reader.topics.items()) or 'none'
        _bad(source, f'no topic ending in /orientation of type {ORIENTATION_TYPE}; topics: '
             f'{found}{cut}')
    twist = _pick_topic(source, reader.topics, '/twist', TWIST_TYPE)

    stamps, quats, omega_at = [], [], {}
    recorded = reader.messages([orientation] + ([twist] if twist else []))
    try:
        for message, ns, values in stamped_values(recorded, twist):
            if message.topic == twist:
                if len(omega_at) == MAX_PLOT_SAMPLES and ns not in omega_at:
                    _bad(source, f'{shown_name(twist)}: plot draws at most '
                         f'{MAX_PLOT_SAMPLES} samples, the bag has more')
                omega_at[ns] = values
            else:
                if len(stamps) == MAX_PLOT_SAMPLES:
                    _bad(source, f'{shown_name(orientation)}: plot draws at most '
                         f'{MAX_PLOT_SAMPLES} samples, the bag has more')
                stamps.append(ns)
                quats.append(values)
    except OrientationError:
        raise
    except Undecodable as err:
        _bad(source, f'{shown_name(err.message.topic)}: a message at log time '
             f'{err.message.log_time} ns does not deserialize as '
             f'{shown_name(err.message.type)}: {err.reason}')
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
    source : str or os.PathLike
        The path.

    Returns
    -------
    Series
        t (s), quaternions (x, y, z, w), ω (rad/s), α (rad/s²), V, a label, a note
        saying how α was obtained if it was not analytic, and j (rad/s³) if the source
        carries it (a plan json), else None.

    Raises
    ------
    OrientationError
        A one-line message naming ``source`` and what is wrong with it: also a source that
        is neither a regular file nor a directory (a FIFO, a device), a plan file of more
        than ``MAX_PLAN_BYTES``, a plan json nested deeper than ``MAX_JSON_DEPTH`` or with a
        number longer than ``MAX_NUMBER_CHARS``, a bag of more than ``MAX_PLOT_SAMPLES``.

    """
    if isinstance(source, os.PathLike):
        source = os.fspath(source)
    if not isinstance(source, str) or '\0' in source:
        fail('source', 'must be the path of a plan file, a bag directory or an .mcap file',
             brief(source))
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
            data = stream.read(len(MAGIC))
            if not data.startswith(MAGIC) and not source.endswith('.mcap'):
                size = os.fstat(fd).st_size
                if size > MAX_PLAN_BYTES:
                    _bad(source, f'a plan file must be at most {MAX_PLAN_BYTES} bytes, got '
                         f'{size}')
                data += stream.read(MAX_PLAN_BYTES + 1 - len(data))
        except OSError as err:
            _bad(source, f'cannot read: {err.strerror or err}')
    if data.startswith(MAGIC) or source.endswith('.mcap'):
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
