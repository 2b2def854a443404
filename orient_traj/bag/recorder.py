"""
One recorded run of the node: a bag directory named after the run, its topics and parameters.

``Recorder(record_dir, run_name, topics, parameters, package_version)`` is a
:class:`~orient_traj.bag.writer.BagWriter` on ``record_dir/run_name/`` (made unique with a
``_2``, ``_3``... suffix if that directory exists) with every ``(name, type_name, qos)`` of
``topics`` declared and the metadata record ``orient_traj`` written first: the run's
``parameters`` (strings as they are, other values as JSON, :func:`parameters_record`), plus
``package_version`` and ``run_name``.  Then ``write(topic, data, stamp_ns)`` and ``close()``
as for the writer; ``recorder.path`` is the bag directory and ``recorder.error`` the first
write error (``None`` while all is well).

Each retarget of a run (the rest of the stream replaced, from one sample on, by a new plan)
is one more metadata record, ``orient_traj.retarget.<number>``: :func:`retarget_record`
makes it, ``recorder.add_metadata(*record)`` queues it, and :func:`read_retargets` reads the
records of a bag back, in order of number, with a one-line problem for each malformed one.

"""
from collections.abc import Callable, Iterable, Mapping
import json
import math
import os
import re
from typing import Any, NamedTuple

from mcap.writer import LIBRARY_IDENTIFIER
import numpy as np
import numpy.typing as npt

from orient_traj.bag.writer import BagWriter, FLUSH_INTERVAL
from orient_traj.errors import clip_printable, fail, OrientationError, shown
from orient_traj.rotations.kinds import to_quaternion
from orient_traj.text import format_orientation, parse_orientation
from orient_traj.trajectory import MAX_DURATION, MAX_SAMPLES
from rclpy.qos import QoSProfile

#: The name of a retarget record is this followed by its number (1, 2, ... per run).
RETARGET_PREFIX = 'orient_traj.retarget.'
#: Where a retarget's request came from: the ~/goal topic or the ~/start service.
RETARGET_SOURCES = ('goal', 'start')
#: The keys of a retarget record, in the order written.
RETARGET_KEYS = ('number', 'source', 'received_ns', 'stamp_ns', 'sample', 'latency_ms',
                 'from_orientation', 'from_velocity', 'from_acceleration', 'goal', 'duration',
                 'samples')
_WHOLE_TEXT = re.compile(r'-?[0-9]{1,30}')
_NUMBER_SUFFIX = re.compile(r'[1-9][0-9]{0,18}')
# The longest number text read back: a repr float takes at most 24 characters.
_MAX_NUMBER_CHARS = 64
#: The latest time a record holds, ns (a bag's times are unsigned 64-bit integers), and the
#: largest sample index of a run's stream.
MAX_NS = 2 ** 64 - 1
MAX_SAMPLE = 2 ** 63 - 1
#: The longest latency or wait a record holds, ms: the span of a bag's times.
MAX_MS = 2 ** 64 / 1e6


class Retarget(NamedTuple):
    """
    One retarget record read back (see :func:`retarget_record` for the meaning of each).

    ``from_velocity`` and ``from_acceleration`` are (x, y, z) tuples of floats; the
    orientations stay text.
    """

    number: int
    source: str
    received_ns: int
    stamp_ns: int
    sample: int
    latency_ms: float
    from_orientation: str
    from_velocity: tuple[float, float, float]
    from_acceleration: tuple[float, float, float]
    goal: str
    duration: float
    samples: int
    waited_ms: float = 0.0


def _reserve(record_dir: str, run_name: str) -> str:
    os.makedirs(record_dir, exist_ok=True)
    candidate, suffix = run_name, 1
    while True:
        path = os.path.join(record_dir, candidate)
        try:
            os.mkdir(path)
            return path
        except FileExistsError:
            suffix += 1
            candidate = f'{run_name}_{suffix}'


def parameters_record(parameters: Mapping[Any, Any], package_version: str,
                      run_name: str) -> dict[str, str]:
    """
    Return the ``orient_traj`` metadata record: every value as a string.

    Parameters
    ----------
    parameters : dict
        Parameter name to value; strings are kept, other values written as JSON.
    package_version : str
        The orient_traj version that recorded the run.
    run_name : str
        The run's name (its directory name).

    Returns
    -------
    dict of str to str
        The record's key-value pairs.

    """
    record = {str(key): value if isinstance(value, str) else json.dumps(value)
              for key, value in parameters.items()}
    record['package_version'] = str(package_version)
    record['run_name'] = str(run_name)
    return record


class Recorder(BagWriter):
    """
    One recorded run: ``record_dir/run_name/`` with its topics and parameters.

    Parameters
    ----------
    record_dir : str
        Where run directories go.
    run_name : str
        The run's name (see :func:`orient_traj.bag.naming.run_name`); a suffix is added if
        a directory of that name exists.
    topics : iterable of (str, str, rclpy.qos.QoSProfile)
        Topic name, type name and offered QoS of every published topic.
    parameters : dict
        The run's parameters, written in the ``orient_traj`` metadata record.
    package_version : str
        The orient_traj version.
    on_error : callable, optional
        Called once with a one-line message on the first write error.
    flush_interval : float, optional
        Longest time in seconds a message stays in memory before reaching the file.

    """

    def __init__(self, record_dir: str, run_name: str,
                 topics: Iterable[tuple[str, str, QoSProfile]], parameters: Mapping[Any, Any],
                 package_version: str, *, on_error: Callable[[str], object] | None = None,
                 flush_interval: float = FLUSH_INTERVAL):
        reserve_error: OSError | None
        try:
            bag_dir = _reserve(record_dir, run_name)
        except OSError as err:
            bag_dir = os.path.join(record_dir, run_name)
            reserve_error = err
        else:
            reserve_error = None
        self.run_name = os.path.basename(bag_dir)
        super().__init__(bag_dir, library=f'orient_traj {package_version}; {LIBRARY_IDENTIFIER}',
                         on_error=on_error, flush_interval=flush_interval)
        if reserve_error is not None:
            self._fail(reserve_error)
        self.add_metadata('orient_traj',
                          parameters_record(parameters, package_version, self.run_name))
        for name, type_name, qos in topics:
            self.add_topic(name, type_name, qos)

    def discard(self) -> None:
        """Close the bag, then remove it (its files and directory): a run that never was."""
        self.close()
        for name in (self.file_name, 'metadata.yaml'):
            try:
                os.remove(os.path.join(self.path, name))
            except OSError:
                pass
        try:
            # Only if nothing else came to be in it.
            os.rmdir(self.path)
        except OSError:
            pass


def _whole(name: str, value: object, least: int, most: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
        fail(name, f'must be an integer >= {least}', shown(value))
    if most is not None and value > most:
        fail(name, f'must be an integer from {least} to {most}', shown(value))
    return int(value)


def _finite(name: str, value: object, least: float = -math.inf,
            most: float = math.inf) -> float:
    number = float('nan')
    if not isinstance(value, (bool, str)):
        try:
            number = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            pass
    if not math.isfinite(number) or number < least:
        rule = 'must be a finite number' + (f' >= {least:g}' if least > -math.inf else '')
        fail(name, rule, shown(value))
    if number > most or (least == -math.inf and number < -most):
        span = f'{-most:g} to {most:g}' if least == -math.inf else f'{least:g} to {most:g}'
        fail(name, f'must be a finite number from {span}', shown(value))
    return number


def _numbers(name: str, value: npt.ArrayLike, count: int) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        fail(name, f'must be {count} finite numbers', shown(value))
    if array.shape != (count,) or not np.isfinite(array).all():
        fail(name, f'must be {count} finite numbers',
             f'shape {array.shape}' if array.shape != (count,) else shown(array.tolist()))
    return array


def _vector_text(name: str, value: npt.ArrayLike) -> str:
    return ', '.join(repr(float(v)) for v in _numbers(name, value, 3))


def retarget_record(number: int, *, source: str, received_ns: int, stamp_ns: int,
                    sample: int, latency_ms: float, waited_ms: float = 0.0,
                    orientation: npt.ArrayLike,
                    velocity: npt.ArrayLike, acceleration: npt.ArrayLike,
                    goal: 'str | npt.ArrayLike', duration: float,
                    samples: int) -> tuple[str, dict[str, str]]:
    """
    Return the metadata record of one retarget: its name and its values as strings.

    Parameters
    ----------
    number : int
        The retarget's number in the run: 1, 2, ...
    source : str, keyword-only
        ``'goal'`` (the ``~/goal`` topic) or ``'start'`` (the ``~/start`` service).
    received_ns : int, keyword-only
        When the request arrived, ns on the node's clock.
    stamp_ns : int, keyword-only
        The header stamp of the first sample of the new plan, ns on the node's clock.
    sample : int, keyword-only
        That sample's index in the run's stream.
    latency_ms : float, keyword-only
        From the request's arrival (or, where the node first had to follow its plan until a
        plan from its state could keep the limits, from then) to publishing that sample, ms
        (written ``%.3f``).
    waited_ms : float, keyword-only
        How long it followed its plan that way first, ms (0: not at all).
    orientation : array_like, shape (4,), keyword-only
        Where the new plan starts: a unit quaternion x, y, z, w.
    velocity, acceleration : array_like, shape (3,), keyword-only
        ω (rad/s) and α (rad/s²) it starts with, parent frame.
    goal : str or array_like, shape (4,), keyword-only
        The new goal: orientation text (kept as given) or a unit quaternion x, y, z, w.
    duration : float, keyword-only
        The new plan's duration, s.
    samples : int, keyword-only
        The new plan's samples.

    Returns
    -------
    name : str
        ``orient_traj.retarget.<number>``.
    record : dict of str to str
        ``number``, ``source``, ``received_ns``, ``stamp_ns``, ``sample``, ``latency_ms``,
        ``from_orientation`` and ``goal`` (orientation text, full precision),
        ``from_velocity`` and ``from_acceleration`` (``'x, y, z'``, each float as its repr,
        so that it reads back exactly), ``duration`` (repr) and ``samples``.

    Raises
    ------
    orient_traj.OrientationError
        A ``ValueError`` naming the input: an integer that is not one (or below its least
        value: 1 for ``number`` and ``samples``, 0 for the others), a number or vector that
        is not finite, a quaternion that is not unit, goal text that does not parse, an
        unknown source; a value past what a run holds (times above :data:`MAX_NS` ns, a
        ``sample`` above :data:`MAX_SAMPLE`, ``samples`` above a plan's 2,000,000, a latency
        or wait beyond :data:`MAX_MS` ms, a ``duration`` above a plan's 1e6 s).

    Examples
    --------
    >>> name, record = retarget_record(
    ...     1, source='goal', received_ns=5, stamp_ns=7, sample=3, latency_ms=0.002,
    ...     orientation=[0, 0, 0, 1], velocity=[0, 0, 0.5], acceleration=[0, 0, 0],
    ...     goal='rpy(0, 0, 1)', duration=2.0, samples=201)
    >>> name, record['latency_ms'], record['from_velocity']
    ('orient_traj.retarget.1', '0.002', '0.0, 0.0, 0.5')

    """
    number = _whole('number', number, 1)
    if source not in RETARGET_SOURCES:
        fail('source', f'must be one of {", ".join(RETARGET_SOURCES)}', shown(source))
    start = to_quaternion('quaternion', _numbers('orientation', orientation, 4),
                          name='orientation')
    if isinstance(goal, str):
        parse_orientation(goal, name='goal')
        goal_text = goal
    else:
        goal_text = format_orientation(
            to_quaternion('quaternion', _numbers('goal', goal, 4), name='goal'))
    record = {
        'number': str(number),
        'source': source,
        'received_ns': str(_whole('received_ns', received_ns, 0, MAX_NS)),
        'stamp_ns': str(_whole('stamp_ns', stamp_ns, 0, MAX_NS)),
        'sample': str(_whole('sample', sample, 0, MAX_SAMPLE)),
        'latency_ms': '%.3f' % _finite('latency_ms', latency_ms, most=MAX_MS),
        'waited_ms': '%.3f' % _finite('waited_ms', waited_ms, 0.0, MAX_MS),
        'from_orientation': format_orientation(start),
        'from_velocity': _vector_text('velocity', velocity),
        'from_acceleration': _vector_text('acceleration', acceleration),
        'goal': goal_text,
        'duration': repr(_finite('duration', duration, 0.0, MAX_DURATION)),
        'samples': str(_whole('samples', samples, 1, MAX_SAMPLES)),
    }
    return f'{RETARGET_PREFIX}{number}', record


def _read_whole(key: str, text: str, least: int, most: int) -> int:
    if not _WHOLE_TEXT.fullmatch(text):
        fail(key, f'must be an integer >= {least}', shown(text))
    return _whole(key, int(text), least, most)


def _read_finite(key: str, text: str, least: float = -math.inf,
                 most: float = math.inf) -> float:
    try:
        number = float(text) if len(text) <= _MAX_NUMBER_CHARS else math.nan
    except ValueError:
        number = math.nan
    if not math.isfinite(number):
        fail(key, 'must be a finite number', shown(text))
    return _finite(key, number, least, most)


def _read_vector(key: str, text: str) -> tuple[float, float, float]:
    parts = text.split(',', 3)
    if len(parts) != 3:
        fail(key, 'must be 3 finite numbers x, y, z', shown(text))
    x, y, z = (_read_finite(key, part.strip()) for part in parts)
    return x, y, z


def _read_retarget(number: int, record: Mapping[str, str]) -> Retarget:
    missing = [key for key in RETARGET_KEYS if key not in record]
    if missing:
        others = f' (and {", ".join(missing[1:])})' if len(missing) > 1 else ''
        fail(missing[0], 'must be a key of a retarget record', f'missing{others}')
    if _read_whole('number', record['number'], 1, MAX_SAMPLE) != number:
        fail('number', f'must be the number in the name, {number}', shown(record['number']))
    if record['source'] not in RETARGET_SOURCES:
        fail('source', f'must be one of {", ".join(RETARGET_SOURCES)}', shown(record['source']))
    return Retarget(
        number, record['source'], _read_whole('received_ns', record['received_ns'], 0, MAX_NS),
        _read_whole('stamp_ns', record['stamp_ns'], 0, MAX_NS),
        _read_whole('sample', record['sample'], 0, MAX_SAMPLE),
        _read_finite('latency_ms', record['latency_ms'], most=MAX_MS), record['from_orientation'],
        _read_vector('from_velocity', record['from_velocity']),
        _read_vector('from_acceleration', record['from_acceleration']), record['goal'],
        _read_finite('duration', record['duration'], 0.0, MAX_DURATION),
        _read_whole('samples', record['samples'], 1, MAX_SAMPLES),
        _read_finite('waited_ms', record.get('waited_ms', '0'), 0.0, MAX_MS))


def read_retargets(metadata: Mapping[str, Mapping[str, str]]
                   ) -> tuple[list[Retarget], list[str]]:
    """
    Read the retarget records among a bag's metadata records, in order of number.

    Parameters
    ----------
    metadata : dict of str to dict of str to str
        Every metadata record by name (:attr:`orient_traj.bag.reader.BagReader.metadata`);
        those not named ``orient_traj.retarget.*`` are passed over.

    Returns
    -------
    retargets : list of Retarget
        The well-formed records, by number (numeric order: 10 after 9).
    problems : list of str
        One line per malformed record, in order of name: ``metadata <name>: <key>: <rule>:
        <value>`` (a name that does not end in a number, a missing key, a value that is not
        what :func:`retarget_record` writes).

    """
    found: list[Retarget] = []
    problems: list[str] = []
    for name in sorted(name for name in metadata if name.startswith(RETARGET_PREFIX)):
        suffix = name[len(RETARGET_PREFIX):]
        try:
            if not _NUMBER_SUFFIX.fullmatch(suffix):
                fail('name', f'must be {RETARGET_PREFIX} and a number 1, 2, ...',
                     f'ends in {shown(suffix)}')
            found.append(_read_retarget(int(suffix), metadata[name]))
        except OrientationError as err:
            problems.append(f'metadata {clip_printable(name)}: {err}')
    found.sort(key=lambda retarget: retarget.number)
    return found, problems


def retarget_times(reader: Any, t: npt.ArrayLike) -> tuple[list[float], int, list[str]]:
    """
    Return the times of a bag's retargets on the time axis of its samples `t`.

    Parameters
    ----------
    reader : orient_traj.bag.reader.BagReader
        The bag, opened.
    t : array_like, shape (N,)
        The samples' times, s from the bag's first message (as the node stamps its first
        sample), in order.

    Returns
    -------
    inside : list of float
        The times of the well-formed retargets within ``[t[0], t[-1]]``, by number.
    outside : int
        How many well-formed retargets lie outside the samples.
    problems : list of str
        What :func:`read_retargets` said of the malformed records.

    """
    found, problems = read_retargets(reader.metadata)
    times = [(item.stamp_ns - reader.start_ns) / 1e9 for item in found]
    t = np.asarray(t, dtype=float)
    inside = [at for at in times if t[0] <= at <= t[-1]]
    return inside, len(times) - len(inside), problems
