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

The result holds the messages sent and each one's lateness: the monotonic time when
``publish`` returned minus its due time.

"""
import importlib
import math
import threading
import time
import warnings

import numpy as np
from orient_traj.bag.errors import BagError
from orient_traj.bag.reader import BagReader
import rclpy
from rclpy.duration import Duration, Infinite
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

NODE_NAME = 'orient_traj_replay'
CLOCK_TOPIC = '/clock'
#: /clock messages per second of bag time.
CLOCK_RATE = 40.0
#: Longest wait in seconds for reliable subscribers to acknowledge at the end.
ACK_TIMEOUT = 5.0
# Sleep until this close to a due time; the rest is spent yielding, for sub-ms lateness.
_SPIN_NS = 300_000
_POLICIES = {
    'history': HistoryPolicy, 'reliability': ReliabilityPolicy,
    'durability': DurabilityPolicy, 'liveliness': LivelinessPolicy,
}


def _duration(entry):
    nanoseconds = int(entry['sec']) * 10 ** 9 + int(entry['nsec'])
    # Foxy-era implementations wrote their own "infinite" (2^31-1 s or more).
    if nanoseconds >= Infinite.nanoseconds or int(entry['sec']) >= 2 ** 31 - 1:
        return Infinite
    return Duration(nanoseconds=nanoseconds)


def qos_from_dict(profile):
    """
    Rebuild an rclpy QoS profile from a rosbag2 metadata entry.

    Parameters
    ----------
    profile : dict
        ``history``, ``depth``, ``reliability``, ``durability``, ``deadline``, ``lifespan``,
        ``liveliness``, ``liveliness_lease_duration``, ``avoid_ros_namespace_conventions``;
        policies as names (version 9) or numbers (version 8 and older).

    Returns
    -------
    rclpy.qos.QoSProfile
        The profile; policies the graph reported as ``unknown`` become the defaults
        (keep last 10), as rosbag2 does when it adapts a recorded offer.

    """
    values = {}
    for key, policy in _POLICIES.items():
        raw = profile.get(key, 'system_default')
        try:
            value = policy(raw) if isinstance(raw, int) else policy[str(raw).upper()]
        except (KeyError, ValueError):
            value = policy.SYSTEM_DEFAULT
        if value.name == 'UNKNOWN':
            value = policy.SYSTEM_DEFAULT
        values[key] = value
    depth = int(profile.get('depth', 0) or 0)
    if values['history'] != HistoryPolicy.KEEP_ALL:
        values['history'] = HistoryPolicy.KEEP_LAST
        depth = depth if depth > 0 else 10
    return QoSProfile(
        depth=max(depth, 1), **values,
        deadline=_duration(profile.get('deadline', {'sec': 0, 'nsec': 0})),
        lifespan=_duration(profile.get('lifespan', {'sec': 0, 'nsec': 0})),
        liveliness_lease_duration=_duration(
            profile.get('liveliness_lease_duration', {'sec': 0, 'nsec': 0})),
        avoid_ros_namespace_conventions=bool(
            profile.get('avoid_ros_namespace_conventions', False)))


def message_class(type_name):
    """
    Import the Python class of ``pkg/msg/Type``.

    Parameters
    ----------
    type_name : str
        The recorded type name.

    Returns
    -------
    type
        The generated message class.

    """
    parts = type_name.split('/')
    if len(parts) != 3 or not all(parts):
        raise BagError(f'type: must be pkg/msg/Type, got {type_name!r}')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except (ImportError, AttributeError):
        raise BagError(f'type: {type_name} is not installed here, so it cannot be '
                       'published') from None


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

    """
    mapping = {}
    for rule in rules or ():
        source, sep, target = rule.partition(':=')
        if not sep or not source or not target:
            raise BagError(f'remap: must be FROM:=TO, got {rule!r}')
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


def _sleep_until(due_ns):
    while True:
        remaining = due_ns - time.monotonic_ns()
        if remaining <= 0:
            return
        if remaining > _SPIN_NS:
            time.sleep((remaining - _SPIN_NS) / 1e9)
        else:
            # time.sleep(0) yields the core yet comes back within microseconds.
            time.sleep(0)


def _check_number(name, value, minimum, strict):
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not math.isfinite(number) or number < minimum or (strict and number <= minimum):
        rule = f'> {minimum:g}' if strict else f'>= {minimum:g}'
        shown = value if isinstance(value, str) and math.isnan(number) else number
        raise BagError(f'{name}: must be a finite number {rule}, got {shown!r}')
    return number


def _schedule(reader, names, start_offset, clock):
    messages = [(m.log_time, names[m.topic], m.data) for m in reader.messages(list(names))]
    if not messages:
        raise BagError(f'{reader.path}: nothing to replay: no message on '
                       f'{", ".join(sorted(names))}')
    first = messages[0][0] + round(start_offset * 1e9)
    messages = [message for message in messages if message[0] >= first]
    if not messages:
        length = (reader.end_ns - reader.start_ns) / 1e9
        raise BagError(f'start-offset: must be within the bag ({length:.3f} s), '
                       f'got {start_offset:g}')
    if clock:
        last = messages[-1][0]
        step = round(1e9 / CLOCK_RATE)
        ticks = [(t, None, None) for t in range(first, last + 1, step)]
        if ticks[-1][0] != last:
            ticks.append((last, None, None))
        # Each tick goes out just before the messages of its instant.
        messages = sorted(ticks + messages, key=lambda item: (item[0], item[1] is not None))
    return first, messages


def replay(bag, *, rate=1.0, loop=False, topics=None, remap=None, clock=False,
           start_offset=0.0, delay=0.0, wait=5.0, stop=None, on_start=None, warn=None):
    """
    Replay a bag; return a :class:`ReplayResult`.

    Parameters
    ----------
    bag : str
        A bag directory or ``.mcap`` file.
    rate : float, optional
        Speed factor (2.0 = twice as fast).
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
        Called with a one-line message for each recorded topic skipped because its type is
        not installed here (only when ``topics`` is not given; default: ``warnings.warn``).

    Returns
    -------
    ReplayResult
        Messages sent and their lateness.

    """
    rate = _check_number('rate', rate, 0.0, True)
    start_offset = _check_number('start-offset', start_offset, 0.0, False)
    delay = _check_number('delay', delay, 0.0, False)
    wait = _check_number('wait', wait, 0.0, False)
    remap = dict(remap or {})
    reader = BagReader(bag)
    if reader.truncated and reader.message_count == 0:
        raise BagError(f'{reader.path}: truncated before its first complete chunk: no '
                       'message is readable (orient-traj info --reindex keeps what is)')
    chosen = list(reader.topics) if topics is None else list(dict.fromkeys(topics))
    unknown = [name for name in chosen + list(remap) if name not in reader.topics]
    if unknown:
        raise BagError(f'topics: {unknown[0]} is not in the bag; it has '
                       f'{", ".join(reader.topics) or "no topic"}')
    classes = {}
    for name in chosen:
        try:
            classes[name] = message_class(reader.topics[name].type)
        except BagError as err:
            if topics is not None:
                raise
            (warn or warnings.warn)(f'skipping {name}: {err}')
    chosen = [name for name in chosen if name in classes]
    if not chosen:
        raise BagError(f'{reader.path}: nothing to replay: no topic of an installed type')
    index = {name: position for position, name in enumerate(chosen)}
    first, schedule = _schedule(reader, index, start_offset, clock)
    span = schedule[-1][0] - first
    # A loop starts again one typical message period after the last message.
    gaps = np.diff([item[0] for item in schedule if item[1] is not None])
    gaps = gaps[gaps > 0]
    period = int(np.median(gaps)) if len(gaps) else 0

    context = rclpy.Context()
    rclpy.init(context=context)
    node = None
    try:
        node = rclpy.create_node(NODE_NAME, context=context)
        publishers = []
        for name in chosen:
            profiles = reader.topics[name].offered_qos_profiles
            qos = qos_from_dict(profiles[0]) if profiles else QoSProfile(depth=10)
            publishers.append(node.create_publisher(classes[name], remap.get(name, name), qos))
        clock_publisher = clock_class = None
        if clock:
            clock_class = message_class('rosgraph_msgs/msg/Clock')
            clock_publisher = node.create_publisher(
                clock_class, CLOCK_TOPIC,
                QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        stop = stop or threading.Event()
        # Topics without a message to send need no listener.
        awaited = [publishers[target] for target in {item[1] for item in schedule}
                   if target is not None]
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and not stop.is_set() and not all(
                publisher.get_subscription_count() > 0 for publisher in awaited):
            time.sleep(0.01)
        if delay:
            stop.wait(delay)
        lateness, sent, scheduled, clock_sent = [], 0, 0, 0
        publish = [publisher.publish for publisher in publishers]
        now = time.monotonic_ns
        if on_start is not None:
            on_start()
        base = now()
        interrupted = False
        try:
            while not stop.is_set():
                scheduled += sum(1 for item in schedule if item[1] is not None)
                for log_time, target, data in schedule:
                    due = base + round((log_time - first) / rate)
                    _sleep_until(due)
                    if target is None:
                        tick = clock_class()
                        tick.clock.sec, tick.clock.nanosec = divmod(log_time, 10 ** 9)
                        clock_publisher.publish(tick)
                        clock_sent += 1
                        continue
                    publish[target](data)
                    lateness.append(now() - due)
                    sent += 1
                    if stop.is_set():
                        break
                if not loop:
                    break
                base += round((span + period) / rate)
        except KeyboardInterrupt:
            interrupted = True
        acknowledged = True
        ack_deadline = time.monotonic() + ACK_TIMEOUT
        for publisher in publishers:
            remaining = max(0.0, ack_deadline - time.monotonic())
            if not publisher.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9))):
                acknowledged = False
        return ReplayResult(sent, scheduled, np.asarray(lateness, dtype=np.int64),
                            {name: remap.get(name, name) for name in chosen}, acknowledged,
                            clock_sent, interrupted)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
