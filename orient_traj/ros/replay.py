"""
Republish a recorded bag: the recorded bytes, the recorded QoS, the recorded timeline.

``replay(bag, ...)`` publishes every recorded message's serialized bytes unchanged (no
decode, no re-encode) on a publisher made with that topic's recorded QoS profile, at
``start + (log_time - first) / rate`` on the monotonic clock: each message has an
absolute due time, so lateness never accumulates.  Options follow ``ros2 bag play``:
``rate``, ``loop``, ``topics`` (recorded names), ``remap`` (recorded name to published
name), ``clock`` (``rosgraph_msgs/Clock`` on ``/clock`` at 40 Hz of bag time, best
effort like rosbag2's ``ClockQoS``), ``start_offset`` (skip the first seconds of the
bag), ``delay`` (seconds to wait before the first message) and ``wait``: start once every
replayed topic has a matched subscriber, or after ``wait`` seconds (0: at once).  Before
returning it waits (bounded) until reliable subscribers have acknowledged everything.

The messages are read from the bag, and the ``/clock`` ticks made, as they fall due, so
memory does not grow with the bag's length or span (each loop reads the bag again).  What
the bag says is checked before anything is published: a type name must be a message of an
interface package the ament index lists (it never chooses other code to import), a topic
name must be valid, its QoS entries what rosbag2 writes; a topic that fails is skipped
with a one-line warning, or refused if it was asked for by name.

The result holds the messages sent and each one's lateness: the monotonic time when
``publish`` returned minus its due time.

"""
import array
import importlib
import math
import os
import re
import sys
import threading
import time
import warnings

import numpy as np
from orient_traj.bag.errors import BagError
from orient_traj.bag.qos import qos_from_dict
from orient_traj.bag.reader import BagReader
from orient_traj.errors import clip, OrientationError, shown
from orient_traj.ros import compat
import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import InvalidTopicNameException
from rclpy.expand_topic_name import expand_topic_name
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from rclpy.validate_full_topic_name import validate_full_topic_name
from rclpy.validate_topic_name import validate_topic_name

NODE_NAME = 'orient_traj_replay'
CLOCK_TOPIC = '/clock'
#: /clock messages per second of bag time.
CLOCK_RATE = 40.0
#: Longest wait in seconds for reliable subscribers to acknowledge at the end.
ACK_TIMEOUT = 5.0
#: Slowest and fastest ``rate``: beyond them a replay is one message or one instant.
RATE_RANGE = (1e-6, 1e6)
#: Longest ``start_offset``, ``delay`` and ``wait`` in seconds: a bag's times are unsigned
#: 64-bit nanoseconds, so no bag spans more (about 584 years).
MAX_SECONDS = 2 ** 64 / 1e9
#: Message gaps the loop period is the median of (the first ones of the first pass).
PERIOD_SAMPLES = 100_000
# Sleep until this close to a due time; the rest is spent yielding, for sub-ms lateness.
_SPIN_NS = 300_000
# Longer waits are spent on the stop event (in pieces of at most _WAIT_PIECE seconds), so
# that setting it ends a long gap at once.
_EVENT_NS = 20_000_000
_WAIT_PIECE = 3600.0
# rosidl's own rules (rosidl_adapter.parser VALID_PACKAGE_NAME_PATTERN and
# VALID_MESSAGE_NAME_PATTERN): no generated message has another name.
_PACKAGE_NAME = re.compile(r'(?!.*__)(?!.*_$)[a-z][a-z0-9_]*')
_MESSAGE_NAME = re.compile(r'[A-Z][A-Za-z0-9]*')
_INTERFACE_INDEX = os.path.join('share', 'ament_index', 'resource_index', 'rosidl_interfaces')
# Longest text of a bag's (or a value's) quoted in a message.
_SHOWN = 80


def _shown(text):
    """Return `text` as a message quotes it: as is if short and printable, else repr'd."""
    if isinstance(text, str) and text and len(text) <= _SHOWN and text.isprintable() \
            and not text.isspace():
        return text
    return shown(text)


def _interface_prefixes():
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    # Without a sourced ROS, the interfaces are pip-installed into this Python's prefix.
    prefixes.append(sys.prefix)
    return [prefix for prefix in prefixes if prefix]


def _indexed_messages(package):
    """Return the message names the ament index lists for `package`, or None."""
    for prefix in _interface_prefixes():
        path = os.path.join(prefix, _INTERFACE_INDEX, package)
        if os.path.isfile(path):
            with open(path, encoding='utf-8', errors='replace') as stream:
                lines = stream.read().split()
            return {line[4:].rpartition('.')[0] for line in lines if line.startswith('msg/')}
    return None


def message_class(type_name):
    """
    Import the Python class of ``pkg/msg/Type``, if it is an installed message.

    The name comes from a file, so it never chooses what to import on its own: the package
    must be an interface package the ament index lists (``share/ament_index/
    resource_index/rosidl_interfaces/<pkg>`` under a prefix of ``AMENT_PREFIX_PATH`` or
    the Python prefix) with ``Type`` among its messages; only ``<pkg>.msg`` is imported,
    and only a class rosidl generated is returned.

    Parameters
    ----------
    type_name : str
        The recorded type name.

    Returns
    -------
    type
        The generated message class.

    Raises
    ------
    orient_traj.bag.errors.BagError
        One line naming the type and the rule it breaks.

    """
    parts = type_name.split('/') if isinstance(type_name, str) else []
    if len(parts) != 3 or parts[1] != 'msg' or not _PACKAGE_NAME.fullmatch(parts[0]) \
            or not _MESSAGE_NAME.fullmatch(parts[2]):
        raise BagError('type: must be a message type pkg/msg/Type (pkg lower_case, Type '
                       f'CamelCase), got {shown(type_name)}')
    package, _, name = parts
    listed = _indexed_messages(package)
    if listed is None or name not in listed:
        where = 'is not an interface package' if listed is None else 'has no such message'
        raise BagError(f'type: {clip(package)} {where} in the ament index here, so it cannot be '
                       f'published, got {shown(type_name)}')
    try:
        found = getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError):
        found = None
    if not compat.is_generated_message(found, package, name):
        raise BagError(f'type: {clip(type_name)} has no generated Python message class here, '
                       'so it cannot be published')
    return found


def check_topic_name(what, name, error=OrientationError):
    """
    Refuse a name no publisher can have, in one line.

    Parameters
    ----------
    what : str
        What the name is, for the message (``remap``, ``topic``).
    name : str
        A topic name, absolute or relative to the replay node (``/``).
    error : type
        The exception to raise: `BagError` for a name the bag holds.

    Raises
    ------
    orient_traj.OrientationError
        ``what: NAME is not a valid ROS topic name: rule``, as `error`.

    """
    try:
        validate_topic_name(name)
        validate_full_topic_name(expand_topic_name(name, NODE_NAME, '/'))
    except (InvalidTopicNameException, ValueError, TypeError) as err:
        # rclpy's own text is three lines (name, caret) or names rcl's source file.
        rule = str(err).splitlines()[0].partition(', at ')[0].rstrip(':')
        rule = rule.replace('Invalid topic name: ', '').replace(f'{name!r} ', '')
        raise error(f'{what}: {_shown(name)} is not a valid ROS topic name: {rule}') from None


def parse_remap(rules):
    """
    Parse ``FROM:=TO`` rules into a dict.

    Parameters
    ----------
    rules : iterable of str
        The rules as typed.

    Returns
    -------
    dict of str to str
        Recorded topic name to published topic name.

    Raises
    ------
    orient_traj.OrientationError
        For a rule without ``:=`` or whose ``TO`` is not a valid topic name.

    """
    mapping = {}
    for rule in rules or ():
        source, sep, target = rule.partition(':=')
        if not sep or not source or not target:
            raise OrientationError(f'remap: must be FROM:=TO, got {rule!r}')
        check_topic_name('remap', target)
        mapping[source] = target
    return mapping


class ReplayResult:
    """
    What a replay did.

    Attributes
    ----------
    sent : int
        Messages published (``/clock`` not counted).
    scheduled : int
        Messages the bag held for the chosen topics, times the loops begun.
    lateness_ns : numpy.ndarray
        Per published message, publish-return time minus due time (ns).
    topics : dict of str to str
        Recorded name to published name of every replayed topic.
    acknowledged : bool
        True if every reliable subscriber acknowledged everything in time.
    clock_sent : int
        ``/clock`` messages published.
    interrupted : bool
        True if Ctrl-C (or SIGTERM turned into it) ended the replay.

    """

    def __init__(self, sent, scheduled, lateness_ns, topics, acknowledged, clock_sent,
                 interrupted=False):
        self.interrupted = interrupted
        self.sent = sent
        self.scheduled = scheduled
        self.lateness_ns = lateness_ns
        self.topics = topics
        self.acknowledged = acknowledged
        self.clock_sent = clock_sent

    def percentiles_ms(self):
        """Return lateness (p50, p99, max) in ms, or NaNs when nothing was sent."""
        if not len(self.lateness_ns):
            return (math.nan,) * 3
        p50, p99 = np.percentile(self.lateness_ns, [50, 99])
        return p50 / 1e6, p99 / 1e6, float(self.lateness_ns.max()) / 1e6

    def report(self):
        """Return the one-paragraph fidelity report ``--report`` prints."""
        p50, p99, worst = self.percentiles_ms()
        clock = f', {self.clock_sent} on {CLOCK_TOPIC}' if self.clock_sent else ''
        acked = '' if self.acknowledged else ' (some reliable subscribers did not acknowledge)'
        return (f'sent {self.sent} of {self.scheduled} messages on {len(self.topics)} topics'
                f'{clock}{acked}\n'
                f'lateness vs the recorded timeline: p50 {p50:.3f} ms, p99 {p99:.3f} ms, '
                f'max {worst:.3f} ms')


def _sleep_until(due_ns, stop):
    """Return at `due_ns` (monotonic ns), True; or False as soon as `stop` is set."""
    while True:
        remaining = due_ns - time.monotonic_ns()
        if remaining <= 0:
            return not stop.is_set()
        if remaining > _EVENT_NS:
            if stop.wait(min((remaining - _EVENT_NS) / 1e9, _WAIT_PIECE)):
                return False
        elif remaining > _SPIN_NS:
            time.sleep((remaining - _SPIN_NS) / 1e9)
        else:
            # time.sleep(0) yields the core yet comes back within microseconds.
            time.sleep(0)


def _check_number(name, value, minimum, strict, maximum=MAX_SECONDS):
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        number = math.nan
    if not math.isfinite(number) or number < minimum or (strict and number <= minimum):
        rule = f'> {minimum:g}' if strict else f'>= {minimum:g}'
        shown = value if isinstance(value, str) and math.isnan(number) else number
        raise OrientationError(f'{name}: must be a finite number {rule}, got {shown!r}')
    if number > maximum:
        raise OrientationError(f'{name}: must be at most {maximum:g}, got {number:g}')
    return number


def _kept(messages, index, first):
    """Yield ``(log_time, target, data)`` of the messages from `first` (ns) on."""
    for message in messages:
        if message.log_time >= first:
            yield message.log_time, index[message.topic], message.data


def _with_ticks(items, first):
    """
    Merge /clock ticks (target None) into `items` as they come.

    Ticks fall on ``first + k / CLOCK_RATE`` up to the last item, then on the last item's
    time; each goes out just before the messages of its instant.

    """
    step = round(1e9 / CLOCK_RATE)
    tick, last = first, None
    for item in items:
        while tick <= item[0]:
            yield tick, None, None
            tick += step
        last = item[0]
        yield item
    if last is not None and tick - step != last:
        yield last, None, None


def _clock_stamp(clock, log_time):
    seconds, nanoseconds = divmod(log_time, 10 ** 9)
    if seconds > 2 ** 31 - 1:
        raise BagError('clock: /clock carries at most 2147483647 s, got a bag time of '
                       f'{log_time} ns')
    clock.sec, clock.nanosec = seconds, nanoseconds


def _first_kept(reader, index, start_offset):
    """Return (first ns, messages skipped, the kept stream) of the chosen topics."""
    messages = reader.messages(list(index))
    head = next(messages, None)
    if head is None:
        raise BagError(f'{reader.path}: nothing to replay: no message on '
                       f'{_listed(index)}')
    first = head.log_time + round(start_offset * 1e9)
    skipped = 0
    while head is not None and head.log_time < first:
        skipped += 1
        head = next(messages, None)
    if head is None:
        length = ((reader.end_ns or 0) - (reader.start_ns or 0)) / 1e9
        raise OrientationError(f'start-offset: must be within the bag ({length:.3f} s), '
                               f'got {start_offset:g}')

    def stream():
        yield head
        yield from messages
    return first, skipped, stream()


def _listed(names, most=10):
    quoted = [_shown(name) for name in list(names)[:most]]
    more = len(names) - len(quoted)
    return ', '.join(quoted) + (f' and {more} more' if more > 0 else '') or 'no topic'


def _publishable(reader, name, remap):
    """Return (class, QoS) of a recorded topic, or raise why it cannot be replayed."""
    info = reader.topics[name]
    if name not in remap:
        check_topic_name('topic', name, BagError)
    if info.serialization_format != 'cdr':
        raise BagError(f'encoding: must be cdr to be published, got '
                       f'{shown(info.serialization_format)}')
    if not info.type:
        raise BagError('type: the channel has no schema, so its type is unknown')
    cls = message_class(info.type)
    profiles = info.offered_qos_profiles
    return cls, qos_from_dict(profiles[0]) if profiles else QoSProfile(depth=10)


def replay(bag, *, rate=1.0, loop=False, topics=None, remap=None, clock=False,
           start_offset=0.0, delay=0.0, wait=5.0, stop=None, on_start=None, warn=None,
           ros_args=None):
    """
    Replay a bag; return a :class:`ReplayResult`.

    The messages are read from the bag as they are due, never all at once; each loop reads
    the bag again.

    Parameters
    ----------
    bag : str
        A bag directory or ``.mcap`` file.
    rate : float, optional
        Speed factor (2.0 = twice as fast), within :data:`RATE_RANGE`.
    loop : bool, optional
        Start again at the end, until ``stop`` is set or Ctrl-C.
    topics : iterable of str, optional
        Recorded topic names to replay (default: all).
    remap : dict of str to str, optional
        Recorded topic name to the name to publish on.
    clock : bool, optional
        Also publish ``/clock`` with the bag's time.
    start_offset : float, optional
        Seconds of the bag to skip.
    delay : float, optional
        Seconds to sleep after the wait, before the first message.
    wait : float, optional
        Longest wait in seconds for a subscriber on every replayed topic.
    stop : threading.Event, optional
        Set it to end the replay early.
    on_start : callable, optional
        Called with no argument just before the first message.
    warn : callable, optional
        Called with a one-line message for each recorded topic skipped because it cannot
        be published here (its type is not an installed message, its name or QoS is not
        valid; only when ``topics`` is not given; default: ``warnings.warn``).
    ros_args : list of str, optional
        The only arguments rcl sees (``--ros-args ...``; default: none, ``sys.argv`` is
        never read).

    Returns
    -------
    ReplayResult
        Messages sent and their lateness.

    Raises
    ------
    orient_traj.OrientationError
        An option that cannot be (a rate, a remap rule, a topic not in the bag, ...).
    orient_traj.bag.errors.BagError
        The bag cannot be read, or holds nothing that can be replayed here.

    """
    player = Player(bag, rate=rate, loop=loop, topics=topics, remap=remap, clock=clock,
                    start_offset=start_offset, delay=delay, wait=wait, warn=warn,
                    ros_args=ros_args)
    return player.play(stop=stop, on_start=on_start)


class Player:
    """
    A bag checked for replay: its options, its topics, its first message; `play` replays it.

    Everything is checked when it is made, before anything is published; the parameters
    are those of `replay`. It plays once: the first pass reads on from the first message
    found here.

    """

    def __init__(self, bag, *, rate=1.0, loop=False, topics=None, remap=None, clock=False,
                 start_offset=0.0, delay=0.0, wait=5.0, warn=None, ros_args=None):
        self.rate = _check_number('rate', rate, 0.0, True, RATE_RANGE[1])
        if self.rate < RATE_RANGE[0]:
            raise OrientationError(f'rate: must be at least {RATE_RANGE[0]:g}, '
                                   f'got {self.rate:g}')
        start_offset = _check_number('start-offset', start_offset, 0.0, False)
        self.delay = _check_number('delay', delay, 0.0, False)
        self.wait = _check_number('wait', wait, 0.0, False)
        self.loop, self.clock = loop, clock
        self.remap = dict(remap or {})
        for target in self.remap.values():
            check_topic_name('remap', target)
        self._rcl_args = _rcl_args(ros_args)
        self.reader = BagReader(bag, metadata=False)  # its metadata records are never used
        if self.reader.truncated and self.reader.message_count == 0:
            raise BagError(f'{self.reader.path}: truncated before its first complete chunk: no '
                           'message is readable (orient-traj info --reindex keeps what is)')
        self._choose(topics, warn or warnings.warn)
        self._index = {name: position for position, name in enumerate(self.chosen)}
        self.first_ns, skipped, self._head = _first_kept(self.reader, self._index, start_offset)
        self._expected = max(0, sum(self.reader.topics[name].message_count
                                    for name in self.chosen) - skipped)

    def _choose(self, topics, warn):
        """Keep the topics to replay that can be published here: `chosen` and their types."""
        reader = self.reader
        chosen = list(reader.topics) if topics is None else list(dict.fromkeys(topics))
        unknown = [name for name in chosen + list(self.remap) if name not in reader.topics]
        if unknown:
            raise OrientationError(f'topics: {_shown(unknown[0])} is not in the bag; it has '
                                   f'{_listed(reader.topics)}')
        self._classes, self._profiles = {}, {}
        for name in chosen:
            try:
                self._classes[name], self._profiles[name] = _publishable(reader, name,
                                                                         self.remap)
            except BagError as err:
                if topics is not None:
                    raise BagError(f'topics: {_shown(name)}: {err}') from None
                warn(f'skipping {_shown(name)}: {err}')
        self.chosen = [name for name in chosen if name in self._classes]
        if not self.chosen:
            raise BagError(f'{reader.path}: nothing to replay: no topic that can be published '
                           'here')

    def play(self, stop=None, on_start=None):
        """
        Replay the bag once (or until `stop` if it loops); return a `ReplayResult`.

        Parameters
        ----------
        stop : threading.Event, optional
            Set it to end the replay early.
        on_start : callable, optional
            Called with no argument just before the first message.

        """
        context = rclpy.Context()
        rclpy.init(args=self._rcl_args, context=context)
        node = None
        try:
            node = rclpy.create_node(NODE_NAME, context=context)
            publishers = [node.create_publisher(self._classes[name],
                                                self.remap.get(name, name),
                                                self._profiles[name]) for name in self.chosen]
            ticks = None
            if self.clock:
                clock_class = message_class('rosgraph_msgs/msg/Clock')
                ticks = clock_class, node.create_publisher(
                    clock_class, CLOCK_TOPIC,
                    QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
            stop = stop or threading.Event()
            self._wait_for_subscribers(publishers, stop)
            if self.delay:
                _sleep_until(time.monotonic_ns() + round(self.delay * 1e9), stop)
            timeline = _Timeline(self, [publisher.publish for publisher in publishers], ticks)
            if on_start is not None:
                on_start()
            timeline.run(stop)
            return ReplayResult(timeline.sent, timeline.scheduled(self._expected),
                                np.frombuffer(timeline.lateness, dtype=np.int64),
                                {name: self.remap.get(name, name) for name in self.chosen},
                                _acknowledged(publishers), timeline.clock_sent,
                                timeline.interrupted)
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=context)

    def _wait_for_subscribers(self, publishers, stop):
        """Wait until every topic with a message to send has a subscriber, or `wait` s."""
        awaited = [publisher for name, publisher in zip(self.chosen, publishers)
                   if self.reader.topics[name].message_count]
        deadline = time.monotonic() + self.wait
        while time.monotonic() < deadline and not stop.is_set() and not all(
                publisher.get_subscription_count() > 0 for publisher in awaited):
            time.sleep(0.01)

    def passes(self):
        """Yield the ``(log_time, target, data)`` of each pass over the bag, as it is read."""
        first, index = self.first_ns, self._index
        messages = _kept(self._head, index, first)
        while True:
            yield _with_ticks(messages, first) if self.clock else messages
            # Each loop reads the bag again.
            messages = _kept(self.reader.messages(self.chosen), index, first)


class _Timeline:
    """The passes of a `Player` published at their due times, and what it took."""

    def __init__(self, player, publish, ticks):
        self._player = player
        self._publish = publish
        # (the Clock class, its publisher) with --clock, else None.
        self._ticks = ticks
        self.lateness = array.array('q')
        # The first pass's message gaps, for the loop period.
        self._gaps = array.array('q')
        self.sent = self.clock_sent = 0
        self.interrupted = False
        self._passes = self._per_pass = self._count = 0

    def run(self, stop):
        """Publish pass after pass until the end (or `stop`, or Ctrl-C)."""
        player = self._player
        base = time.monotonic_ns()
        try:
            for items in player.passes():
                if stop.is_set():
                    break
                self._passes += 1
                last = self._pass(items, base, stop)
                if last is None:
                    break
                if self._passes == 1:
                    self._per_pass = self._count
                if not (player.loop and self._count):
                    break
                # A loop starts again one typical message period after the last.
                period = int(np.median(self._gaps)) if len(self._gaps) else 0
                base += round((last - player.first_ns + period) / player.rate)
        except KeyboardInterrupt:
            self.interrupted = True

    def _pass(self, items, base, stop):
        """Publish one pass; return its last log time, or None if `stop` cut it short."""
        first, rate = self._player.first_ns, self._player.rate
        now = time.monotonic_ns
        self._count, last, previous = 0, first, None
        for log_time, target, data in items:
            due = base + round((log_time - first) / rate)
            if not _sleep_until(due, stop):
                return None
            if target is None:
                clock_class, clock_publisher = self._ticks
                tick = clock_class()
                _clock_stamp(tick.clock, log_time)
                clock_publisher.publish(tick)
                self.clock_sent += 1
                continue
            self._publish[target](data)
            self.lateness.append(now() - due)
            self.sent += 1
            self._count += 1
            if self._passes == 1 and previous is not None and log_time > previous \
                    and len(self._gaps) < PERIOD_SAMPLES:
                self._gaps.append(log_time - previous)
            previous, last = log_time, max(last, log_time)
        return last

    def scheduled(self, expected):
        """Return the messages scheduled: an unfinished first pass counts `expected`."""
        if self._per_pass:
            return self._per_pass * self._passes
        return max(self._count, expected) if self._passes else 0


def _rcl_args(ros_args):
    """Return rcl's arguments of the replay node, or refuse what rcl could not parse."""
    rcl_args = [NODE_NAME] + list(ros_args or ())
    try:
        # Parses as rclpy.init will, without rcl's own log line on a mistake.
        remove_ros_args(rcl_args)
    except RuntimeError as err:
        rule = str(err).partition(', at /')[0].replace('Failed to parse ROS arguments: ', '')
        raise OrientationError(f'ros-args: {rule}') from None
    return rcl_args


def _acknowledged(publishers):
    """Wait (at most ACK_TIMEOUT s in all) until reliable subscribers acknowledged all."""
    acknowledged = True
    deadline = time.monotonic() + ACK_TIMEOUT
    for publisher in publishers:
        remaining = max(0.0, deadline - time.monotonic())
        if not publisher.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9))):
            acknowledged = False
    return acknowledged
