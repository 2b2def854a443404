"""The replay command against bags and arguments made to break it: one line, nothing run."""
import json
import os
import random
import subprocess
import sys
import threading
import time

from mcap.writer import CompressionType, Writer
from orient_traj.bag.errors import BagError
from orient_traj.bag.qos import qos_from_dict
from orient_traj.ros.replay import message_class
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import String
from support import run_cli_batch
import yaml

T0 = 1_765_533_600_000_000_000
STRING = 'std_msgs/msg/String'
PROG = 'orient-traj replay: '
QOS = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
       'durability': 'volatile', 'deadline': {'sec': 0, 'nsec': 0},
       'lifespan': {'sec': 0, 'nsec': 0}, 'liveliness': 'automatic',
       'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
       'avoid_ros_namespace_conventions': False}
MiB = 1024 * 1024
# Room above a warmed-up replay's address space: a copy of the bag or of its /clock ticks
# (hundreds of MiB) does not fit, a replay that streams them does.
MARGIN_BYTES = 256 * MiB
# Type names that picked a module to import: the Zen of Python, venv's program, a module
# that is no interface package, a dunder, a path.
HOSTILE_TYPES = ['this/x/y', 'venv/__main__/y', 'os/msg/system', 'geometry_msgs/msg/__class__',
                 '../x/msg/Y', 'numpy/msg/x', 'numpy/msg/Array', 'json/msg/JSONDecoder',
                 'antigravity/msg/Fly', 'geometry_msgs/msg/NoSuchType', 'geometry_msgs/srv/Pose',
                 'geometry_msgs/msg/Pose/x', 'geometry_msgs/msg/pose', 'Geometry_msgs/msg/Pose',
                 'geometry_msgs.msg/msg/Pose', '']
# What a regression would have imported (none of them is imported by the replay itself).
NEVER_IMPORTED = ['this', 'venv', 'venv.__main__', 'numpy.msg', 'json.msg', 'antigravity',
                  'os.msg', 'x', 'x.msg', 'Geometry_msgs']


def _bag(path, channels, messages=(), compression=CompressionType.ZSTD):
    """
    Write an MCAP file as a hostile recorder could.

    `channels` are (topic, schema name or None, QoS list or raw metadata text, encoding);
    `messages` (topic, log time ns, bytes).

    """
    with open(path, 'wb') as stream:
        writer = Writer(stream, compression=compression)
        writer.start(profile='ros2', library='hostile')
        ids, schemas = {}, {}
        for topic, schema_name, qos, encoding in channels:
            schema_id = 0
            if schema_name is not None:
                if schema_name not in schemas:
                    schemas[schema_name] = writer.register_schema(schema_name, 'ros2msg',
                                                                  b'string data\n')
                schema_id = schemas[schema_name]
            text = qos if isinstance(qos, str) else yaml.safe_dump(qos)
            ids[topic] = writer.register_channel(topic, encoding, schema_id,
                                                 {'offered_qos_profiles': text})
        for topic, log_time, data in messages:
            writer.add_message(ids[topic], log_time, data, log_time)
        writer.finish()
    return str(path)


def _string(text):
    return serialize_message(String(data=text))


def _one_error(result, *fragments, warnings=0):
    status, out, err = result
    lines = err.splitlines()
    assert status == 2, err
    assert 'Traceback' not in err and len(lines) == warnings + 1, err
    assert all(line.startswith(PROG + 'warning: skipping ') for line in lines[:-1]), err
    assert lines[-1].startswith(PROG + 'error: '), err
    for fragment in fragments:
        assert fragment in lines[-1], err
    return lines


_CHILD = """
import json, sys
from orient_traj.cli.bag import replay_main
status = replay_main(sys.argv[2:])
names = json.loads(sys.argv[1])
print(json.dumps({'status': status, 'imported': [n for n in names if n in sys.modules]}))
"""


def _replay_child(argv, env=None):
    done = subprocess.run([sys.executable, '-c', _CHILD, json.dumps(NEVER_IMPORTED)] + argv,
                          capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, **(env or {})))
    lines = done.stdout.splitlines()
    assert done.returncode == 0 and lines, done.stderr
    return json.loads(lines[-1]), lines[:-1], done.stderr


def test_type_names_from_a_bag_never_choose_what_is_imported(tmp_path):
    """Every hostile schema name is skipped in one line, and nothing it names is imported."""
    channels = [(f'/t{i}', name, [QOS], 'cdr') for i, name in enumerate(HOSTILE_TYPES)]
    bag = _bag(tmp_path / 'types.mcap', channels,
               [(f'/t{i}', T0 + i, _string('x')) for i in range(len(HOSTILE_TYPES))])
    outcome, out, err = _replay_child([bag, '--wait', '0'])
    assert outcome == {'status': 2, 'imported': []}, err
    assert out == [] and 'Zen of Python' not in err
    lines = _one_error((2, '', err), 'nothing to replay', warnings=len(HOSTILE_TYPES))
    for i, line in enumerate(lines[:-1]):
        assert line.startswith(f'{PROG}warning: skipping /t{i}: type: '), line
    assert ('is not an interface package in the ament index here, so it cannot be published, '
            "got 'numpy/msg/Array'") in err
    assert "got 'this/x/y'" in err and "got 'venv/__main__/y'" in err
    # Chosen by name, the topic is refused in one line.
    outcome, out, err = _replay_child([bag, '--wait', '0', '--topics', '/t1'])
    assert outcome == {'status': 2, 'imported': []}, err
    _one_error((2, '', err), 'topics: /t1: type: must be a message type pkg/msg/Type')


def test_only_generated_classes_of_indexed_interface_packages_are_taken(tmp_path):
    """A package the ament index lists must still give a class rosidl generated."""
    prefix = tmp_path / 'prefix'
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'rosidl_interfaces'
    index.mkdir(parents=True)
    (index / 'fake_msgs').write_text('msg/Thing.idl\nmsg/Thing.msg\n')
    package = tmp_path / 'python' / 'fake_msgs' / 'msg'
    package.mkdir(parents=True)
    (package.parent / '__init__.py').write_text('')
    (package / '__init__.py').write_text('class Thing:\n    pass\n')
    bag = _bag(tmp_path / 'fake.mcap', [('/thing', 'fake_msgs/msg/Thing', [QOS], 'cdr')],
               [('/thing', T0, _string('x'))])
    outcome, out, err = _replay_child(
        [bag, '--wait', '0'], {'AMENT_PREFIX_PATH': str(prefix),
                               'PYTHONPATH': str(tmp_path / 'python')})
    assert outcome['status'] == 2, err
    assert f'{PROG}warning: skipping /thing: type: fake_msgs/msg/Thing has no generated ' \
           'Python message class here' in err
    assert message_class('std_msgs/msg/String') is String


# Importing these does something; only a child process may try them.
CHILD_ONLY = ('this/x/y', 'venv/__main__/y', 'antigravity/msg/Fly')


@pytest.mark.parametrize('type_name', [name for name in HOSTILE_TYPES if name not in CHILD_ONLY]
                         + [None, 'std_msgs/msg/String\n', 'std_msgs/msg/String/'])
def test_message_class_refuses_names_that_are_no_installed_message(type_name):
    """The library call refuses in one line what the replay would skip."""
    with pytest.raises(BagError) as raised:
        message_class(type_name)
    assert str(raised.value).startswith('type: ') and '\n' not in str(raised.value)


def test_a_huge_type_name_from_a_bag_is_shown_cut_in_a_short_line(tmp_path):
    """200 KB message or package names are refused, and skipped by replay, in short lines."""
    message = 'std_msgs/msg/A' + 'a' * 200_000
    package = 'a' * 200_000 + '/msg/A'
    for name in (message, package):
        with pytest.raises(BagError) as raised:
            message_class(name)
        line = str(raised.value)
        assert len(line) < 300 and '\n' not in line, line
        assert line.endswith(f'… ({len(name)} characters)'), line
    bag = _bag(tmp_path / 'long.mcap', [('/ok', STRING, [QOS], 'cdr'),
                                        ('/message', message, [QOS], 'cdr'),
                                        ('/package', package, [QOS], 'cdr')],
               [('/ok', T0, _string('x')), ('/message', T0 + 1, _string('y')),
                ('/package', T0 + 2, _string('z'))])
    outcome, out, err = _replay_child([bag, '--wait', '0'])
    assert outcome == {'status': 0, 'imported': []}, err
    lines = err.splitlines()
    assert len(lines) == 2 and len(err) < 600, err[:2000]
    assert lines[0].startswith(f'{PROG}warning: skipping /message: type: std_msgs has no such '
                               'message in the ament index here, so it cannot be published, '
                               "got 'std_msgs/msg/Aaaa"), lines[0][:300]
    assert lines[1].startswith(f'{PROG}warning: skipping /package: type: aaaa'), lines[1][:300]
    assert lines[0].endswith('… (200014 characters)'), lines[0]
    assert lines[1].endswith('… (200006 characters)'), lines[1]


_MEMORY_CHILD = """
import json, resource, sys, threading
from orient_traj.ros.replay import replay

def peak():
    with open('/proc/self/status') as status:
        line = [row for row in status if row.startswith('VmPeak:')][0]
    return int(line.split()[1]) * 1024

small, bag, clock, seconds, margin = sys.argv[1:]
replay(small, wait=0)
stop = threading.Event()
timer = threading.Timer(float(seconds), stop.set)
timer.start()
limit = peak() + int(margin)
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
result = replay(bag, clock=clock == 'clock', wait=0, rate=1e6 if clock != 'clock' else 1.0,
                stop=stop)
timer.cancel()
print(json.dumps([result.sent, result.scheduled, result.clock_sent]))
"""


def _under_limit(tmp_path, bag, clock, seconds):
    small = _bag(tmp_path / 'small.mcap', [('/a', STRING, [QOS], 'cdr')],
                 [('/a', T0, _string('warm-up'))])
    done = subprocess.run(
        [sys.executable, '-c', _MEMORY_CHILD, small, bag, clock, str(seconds),
         str(MARGIN_BYTES)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.splitlines()[-1])


def test_clock_ticks_of_a_year_long_bag_are_made_as_they_are_due(tmp_path):
    """--clock over two messages a year apart runs in bounded memory and ticks at once."""
    year = 365 * 86400 * 10 ** 9
    bag = _bag(tmp_path / 'year.mcap', [('/a', STRING, [QOS], 'cdr')],
               [('/a', T0, _string('first')), ('/a', T0 + year, _string('last'))])
    sent, scheduled, clock_sent = _under_limit(tmp_path, bag, 'clock', 1.0)
    # Stopped after 1 s of a year: the first message and about 40 ticks went out.
    assert (sent, scheduled) == (1, 2)
    assert 20 <= clock_sent <= 60


def test_messages_are_read_as_they_are_due_not_all_at_once(tmp_path):
    """A bag holding more than the memory limit (compressed to little) replays whole."""
    count, size = 200, 2 * MiB
    # A byte of noise every 256 compresses some 130 times: a modest ratio no reader refuses.
    payload = bytearray(size)
    payload[::256] = random.Random(3).randbytes(size // 256)
    payload[:4] = b'\0\1\0\0'
    payload = bytes(payload)
    bag = _bag(tmp_path / 'big.mcap', [('/a', STRING, [dict(QOS, depth=1)], 'cdr')],
               [('/a', T0 + i * 1000, payload) for i in range(count)])
    assert os.path.getsize(bag) < count * size / 100
    assert _under_limit(tmp_path, bag, 'no-clock', 60.0) == [count, count, 0]


@pytest.fixture(scope='module')
def plain(tmp_path_factory):
    """Write a bag of two String topics, three messages each, 10 ms apart."""
    path = tmp_path_factory.mktemp('plain') / 'plain.mcap'
    messages = [(topic, T0 + i * 10_000_000, _string(f'{topic} {i}'))
                for i in range(3) for topic in ('/a', '/b')]
    return _bag(path, [('/a', STRING, [QOS], 'cdr'), ('/b', STRING, [QOS], 'cdr')], messages)


def test_numbers_a_replay_cannot_represent_are_refused(plain):
    """Rates, offsets and delays beyond what nanosecond times can carry: one line, status 2."""
    cases = [(['--rate', '1e-300'], 'rate: must be at least 1e-06, got 1e-300'),
             (['--rate', '1e300'], 'rate: must be at most 1e+06, got 1e+300'),
             (['--start-offset', '1e300'],
              'start-offset: must be at most 1.84467e+10, got 1e+300'),
             (['--delay', '1e12'], 'delay: must be at most 1.84467e+10, got 1e+12'),
             (['--wait', '1e300'], 'wait: must be at most 1.84467e+10, got 1e+300'),
             (['--delay', '1e400'], 'delay: must be a finite number >= 0, got inf'),
             (['--start-offset', '1.8e10'], 'start-offset: must be within the bag (0.020 s)')]
    results = run_cli_batch([['replay', plain, '--wait', '0'] + argv for argv, _ in cases])
    for (_, fragment), result in zip(cases, results):
        _one_error(result, fragment)


@pytest.mark.parametrize('key, value, fragment', [
    ('depth', 10 ** 20, 'depth: must be an integer from 0 to 2147483647, got 1000000000000'),
    ('depth', -1, 'depth: must be an integer from 0 to 2147483647, got -1'),
    ('depth', '10', "depth: must be an integer from 0 to 2147483647, got '10'"),
    ('depth', True, 'depth: must be an integer from 0 to 2147483647, got True'),
    ('deadline', {'nsec': 5}, "deadline: must be a mapping of sec and nsec, got {'nsec': 5}"),
    ('deadline', 5, 'deadline: must be a mapping of sec and nsec, got 5'),
    ('lifespan', {'sec': -1, 'nsec': 0}, 'lifespan.sec: must be an integer from 0 to'),
    ('lifespan', {'sec': 1, 'nsec': '0'},
     'lifespan.nsec: must be an integer from 0 to 4294967295'),
    ('liveliness_lease_duration', {'sec': 2 ** 64, 'nsec': 0},
     'liveliness_lease_duration.sec: must be an integer from 0 to 18446744073709551615'),
    ('reliability', 'sometimes', 'reliability: must be one of system_default, reliable, '),
    ('history', 99, 'history: must be one of'),
    ('durability', -2, 'durability: must be one of'),
    ('liveliness', ['automatic'], 'liveliness: must be one of'),
    ('history', 'x' * 1000, 'history: must be one of'),
    ('avoid_ros_namespace_conventions', 'false',
     "avoid_ros_namespace_conventions: must be true or false, got 'false'"),
])
def test_bad_qos_entries_are_refused_naming_the_key(key, value, fragment):
    """A QoS entry rosbag2 would not write is refused; the message names the key."""
    with pytest.raises(BagError) as raised:
        qos_from_dict(dict(QOS, **{key: value}))
    message = str(raised.value)
    assert message.startswith(f'offered_qos_profiles: {key}') and fragment in message
    assert '\n' not in message and len(message) < 200


def test_qos_foxy_infinite_and_missing_keys_keep_their_meaning():
    """Missing keys take the defaults; 2^31-1 s (Foxy's infinite) stays infinite."""
    profile = qos_from_dict({'deadline': {'sec': 2 ** 31 - 1, 'nsec': 4294967295},
                             'depth': 2 ** 31 - 1})
    assert profile.depth == 2 ** 31 - 1 and profile.deadline.nanoseconds == 2 ** 63 - 1
    assert qos_from_dict({}).depth == 10
    with pytest.raises(BagError, match='profile: must be a mapping'):
        qos_from_dict(['depth'])


def test_bag_topics_and_qos_that_cannot_be_published_are_skipped_in_one_line(tmp_path):
    """Invalid names, missing schemas, foreign encodings and bad QoS: a line each."""
    channels = [('/bad name', STRING, [QOS], 'cdr'), ('a//b', STRING, [QOS], 'cdr'),
                ('/x\ny', STRING, [QOS], 'cdr'), ('/{foo}', STRING, [QOS], 'cdr'),
                ('/no_schema', None, [QOS], 'cdr'), ('/json', STRING, [QOS], 'json'),
                ('/deep', STRING, [dict(QOS, depth=10 ** 20)], 'cdr'),
                ('/late', STRING, [dict(QOS, deadline={'nsec': 1})], 'cdr')]
    bag = _bag(tmp_path / 'names.mcap', channels,
               [(topic, T0, _string('x')) for topic, *_ in channels])
    expected = ['/bad name: topic: /bad name is not a valid ROS topic name: topic name must '
                'not contain characters other than alphanumerics',
                'a//b: topic: a//b is not a valid ROS topic name: topic name must not contain '
                "repeated '/'",
                "'/x\\ny': topic: '/x\\ny' is not a valid ROS topic name",
                '/{foo}: topic: /{foo} is not a valid ROS topic name: topic name is invalid: '
                'unknown substitution: {foo}',
                '/no_schema: type: the channel has no schema',
                "/json: encoding: must be cdr to be published, got 'json'",
                '/deep: offered_qos_profiles: depth: must be an integer from 0 to 2147483647',
                '/late: offered_qos_profiles: deadline: must be a mapping of sec and nsec, '
                "got {'nsec': 1}"]
    argvs = [['replay', bag, '--wait', '0'],
             ['replay', bag, '--wait', '0', '--topics', '/deep'],
             ['replay', bag, '--wait', '0', '--topics', '/no_schema'],
             ['replay', bag, '--wait', '0', '--remap', '/bad name:=/good', '--topics',
              '/bad name', '--report']]
    everything, deep, no_schema, renamed = run_cli_batch(argvs)
    lines = _one_error(everything, 'nothing to replay: no topic that can be published',
                       warnings=len(expected))
    for line, text in zip(lines, expected):
        assert line.startswith(f'{PROG}warning: skipping {text}'), line
    _one_error(deep, 'topics: /deep: offered_qos_profiles: depth: must be an integer')
    _one_error(no_schema, 'topics: /no_schema: type: the channel has no schema')
    # A name the bag got wrong is fine once remapped.
    assert renamed[0] == 0 and renamed[2] == '', renamed
    assert renamed[1].startswith('sent 1 of 1 messages on 1 topics')


def test_empty_bags_and_bad_remaps_are_one_line(tmp_path, plain):
    """A bag without topics or messages, a remap to an invalid name, a long topic list."""
    empty = _bag(tmp_path / 'empty.mcap', [])
    silent = _bag(tmp_path / 'silent.mcap', [('/a', STRING, [QOS], 'cdr')])
    many = _bag(tmp_path / 'many.mcap', [(f'/t{i}', STRING, [QOS], 'cdr') for i in range(500)],
                [('/t0', T0, _string('x'))])
    results = run_cli_batch([
        ['replay', empty, '--wait', '0'],
        ['replay', silent, '--wait', '0'],
        ['replay', plain, '--wait', '0', '--remap', '/a:=/bad name'],
        ['replay', plain, '--wait', '0', '--remap', '/a:=a//b'],
        ['replay', many, '--wait', '0', '--topics', '/nope'],
        ['replay', plain, '--wait', '0', '--topics', '/x\ny']])
    _one_error(results[0], 'nothing to replay: no topic that can be published')
    _one_error(results[1], 'nothing to replay: no message on /a')
    _one_error(results[2], 'remap: /bad name is not a valid ROS topic name: topic name must '
                           'not contain characters')
    _one_error(results[3], 'remap: a//b is not a valid ROS topic name: topic name must not '
                           "contain repeated '/'")
    line = _one_error(results[4], 'topics: /nope is not in the bag; it has /t0, /t1')[-1]
    assert line.endswith('/t9 and 490 more') and len(line) < 300
    _one_error(results[5], "topics: '/x\\ny' is not in the bag")


def test_clock_beyond_what_its_stamp_carries_is_one_line(tmp_path):
    """Bag times past 2^31 s cannot go out on /clock: refused in one line, status 2."""
    late = (2 ** 31) * 10 ** 9
    bag = _bag(tmp_path / 'late.mcap', [('/a', STRING, [QOS], 'cdr')],
               [('/a', late, _string('x'))])
    (result,) = run_cli_batch([['replay', bag, '--wait', '0', '--clock']])
    _one_error(result, 'clock: /clock carries at most 2147483647 s, got a bag time of '
                       f'{late} ns')


class _Listener:
    """Raw subscriptions on /a and /b in their own context and executor thread."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('hostile_replay_listener', context=self.context)
        self.received = {'/a': [], '/b': []}
        self.lock = threading.Lock()
        for name in self.received:
            self.node.create_subscription(String, name, self._store(name),
                                          QoSProfile(depth=100), raw=True)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.running = True
        self.thread.start()

    def _store(self, name):
        def store(data):
            with self.lock:
                self.received[name].append(data)
        return store

    def _spin(self):
        while self.running:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        self.running = False
        self.thread.join()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def test_remap_renames_only_the_bag_topics_not_rcl_globally(plain):
    """Swapping two topics of one type swaps them; rcl sees no remap rule of its own."""
    listener = _Listener()
    try:
        done = subprocess.run(
            [sys.executable, '-m', 'orient_traj.cli', 'replay', plain, '--wait', '5',
             '--remap', '/a:=/b', '/b:=/a', '--report'],
            capture_output=True, text=True, timeout=60)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and sum(map(len, listener.received.values())) < 6:
            time.sleep(0.05)
    finally:
        listener.close()
    assert done.returncode == 0, done.stderr
    assert 'deprecated' not in done.stderr and done.stderr == '', done.stderr
    received = {name: [deserialize_message(data, String).data for data in raw]
                for name, raw in listener.received.items()}
    assert received == {'/a': [f'/b {i}' for i in range(3)], '/b': [f'/a {i}' for i in range(3)]}


def test_bad_ros_args_are_one_line_before_rcl_sees_them(plain):
    """A --ros-args section rcl cannot parse: one line of ours, none of rcl's, status 2."""
    for section, fragment in ((['-r', 'bad'], "ros-args: Couldn't parse remap rule: '-r bad'"),
                              (['--log-level', 'loud'], "ros-args: Couldn't parse log level")):
        done = subprocess.run(
            [sys.executable, '-m', 'orient_traj.cli', 'replay', plain, '--wait', '0',
             '--ros-args'] + section, capture_output=True, text=True, timeout=60)
        _one_error((done.returncode, done.stdout, done.stderr), fragment)
