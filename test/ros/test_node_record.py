"""Runs recorded by the node, read back by rosbags and mcap_ros2, and replayed."""
import functools
import glob
import hashlib
import itertools
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap_ros2.reader import read_ros2_messages
from nav_msgs.msg import Path
import orient_traj as ot
from orient_traj.ros.node import OrientTrajNode
from orient_traj.ros.spinning import Spinner
import pytest
import rclpy
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from std_srvs.srv import Trigger
from support import wait as support_wait
# The same field walk the bag writer's tests use for every reader's message objects.
from test_bag_writer import tree
from visualization_msgs.msg import MarkerArray
import yaml

BIN = pathlib.Path(sys.executable).parent
TYPES = {'pose': PoseStamped, 'orientation': QuaternionStamped, 'twist': TwistStamped,
         'path': Path, 'markers': MarkerArray}
DEEP = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
_names = itertools.count(1)


@pytest.fixture(scope='module', autouse=True)
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


wait = functools.partial(support_wait, timeout=20.0)


class Listener:
    """Raw subscriptions to the node's five topics, spun by a thread of their own."""

    def __init__(self):
        self.node = rclpy.create_node(f'test_record_listener_{next(_names)}')
        self.raw = {topic: [] for topic in TYPES}
        self.subscriptions = [
            self.node.create_subscription(
                msg_type, f'/orient_traj/{topic}', self.raw[topic].append,
                LATCHED if topic in ('path', 'markers') else DEEP, raw=True)
            for topic, msg_type in TYPES.items()]
        executor = SingleThreadedExecutor()
        executor.add_node(self.node)
        self.spinner = Spinner(executor)

    def wait_for_publishers(self):
        wait(lambda: all(s.get_publisher_count() for s in self.subscriptions), 'discovery')

    def received(self):
        return {topic: [padded(data) for data in raw] for topic, raw in self.raw.items()}

    def close(self):
        # Nothing may spin a node being destroyed (a crash, not an error: ros2/rclpy#663).
        self.spinner.stop()
        self.node.destroy_node()


@pytest.fixture
def listener():
    made = Listener()
    yield made
    made.close()


class InProcess:
    """The node in this process, spun as main() spins it."""

    def __init__(self, **overrides):
        self.node = OrientTrajNode(parameter_overrides=[
            Parameter(name, value=value) for name, value in overrides.items()])
        executor = MultiThreadedExecutor(num_threads=3)
        executor.add_node(self.node)
        self.spinner = Spinner(executor)

    def run_to_end(self, samples):
        """Start a run and wait until its streaming thread has ended (and closed its bag)."""
        self.node.start_run()
        run = self.node._run
        wait(lambda: not run.thread.is_alive(), 'the end of the run')
        assert run.published == samples and run.end == 'completed'

    def close(self):
        self.spinner.stop()
        self.node.destroy_node()


def launch(*ros_args):
    return subprocess.Popen([str(BIN / 'orient_traj_node'), '--ros-args', *ros_args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def end(process, signum):
    """Send `signum` and return (exit status, log); the node must be gone within 5 s."""
    process.send_signal(signum)
    try:
        status = process.wait(timeout=5)
    finally:
        if process.poll() is None:
            process.kill()
    return status, process.stderr.read() + process.stdout.read()


def bags(record_dir):
    return sorted(glob.glob(os.path.join(str(record_dir), 'orient_traj_*')))


def stamp_ns(topic, data):
    message = deserialize_message(data, TYPES[topic])
    header = message.markers[0].header if topic == 'markers' else message.header
    return header.stamp.sec * 10**9 + header.stamp.nanosec


def read_rosbags(bag):
    """Return {topic: [(log time, raw bytes, fields)]} through rosbags and its own typestore."""
    typestore = get_typestore(Stores.EMPTY)
    got = {}
    with RosbagsReader(bag) as reader:
        for connection in reader.connections:
            typestore.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        for connection, ns, raw in reader.messages():
            fields = tree(typestore.deserialize_cdr(raw, connection.msgtype))
            got.setdefault(connection.topic, []).append((ns, bytes(raw), fields))
    return got


def read_mcap_ros2(bag):
    """Return {topic: [(log time, fields)]} through mcap_ros2 on the bag's one file."""
    got = {}
    for item in read_ros2_messages(os.path.join(bag, os.path.basename(bag) + '_0.mcap')):
        assert item.log_time_ns == item.publish_time_ns
        got.setdefault(item.channel.topic, []).append((item.log_time_ns, tree(item.ros_msg)))
    return got


def metadata_yaml(bag):
    with open(os.path.join(bag, 'metadata.yaml')) as stream:
        return yaml.safe_load(stream)['rosbag2_bagfile_information']


def parameters_record(bag):
    with open(os.path.join(bag, os.path.basename(bag) + '_0.mcap'), 'rb') as stream:
        return {r.name: r.metadata for r in make_reader(stream).iter_metadata()}['orient_traj']


def padded(data):
    """
    Return serialized bytes padded with zeros to a multiple of 4.

    Between processes the DDS pads the CDR it delivers to 4 bytes; within one it does not.
    Bytes compared after this are the same message, byte for byte.

    """
    return data + bytes(-len(data) % 4)


def check_bag(bag, values):
    """
    Check a closed bag in both readers; return its messages as a subscriber gets them.

    The result is {short topic: [raw bytes]}, each `padded`.

    Every message is stamped (log and publish time) with its header stamp, both readers
    decode the same fields as rclpy does from the same bytes, the counts agree with
    metadata.yaml, and the run's parameters are in the ``orient_traj`` record.

    """
    meta = metadata_yaml(bag)
    counts = {entry['topic_metadata']['name']: entry['message_count']
              for entry in meta['topics_with_message_count']}
    assert list(counts) == [f'/orient_traj/{topic}' for topic in TYPES]
    rosbags_got, mcap_got = read_rosbags(bag), read_mcap_ros2(bag)
    assert {name: len(items) for name, items in rosbags_got.items()} == counts
    assert sum(counts.values()) == meta['message_count']
    raw = {}
    for topic, msg_type in TYPES.items():
        name = f'/orient_traj/{topic}'
        items = rosbags_got[name]
        assert [(ns, fields) for ns, _, fields in items] == mcap_got[name]
        for ns, data, fields in items:
            assert ns == stamp_ns(topic, data)
            assert fields == tree(deserialize_message(data, msg_type))
        raw[topic] = [padded(data) for _, data, _ in items]
    record = parameters_record(bag)
    assert record['package_version'] == ot.__version__
    assert record['run_name'] == os.path.basename(bag)
    for name, value in values.items():
        assert record[name] == value if isinstance(value, str) else (
            json.loads(record[name]) == value), name
    return raw


def slice_of(part, whole):
    """Whether list `part` is a contiguous run of list `whole` (empty counts)."""
    if not part:
        return True
    if part[0] not in whole:
        return False
    first = whole.index(part[0])
    return whole[first:first + len(part)] == part


def test_every_run_is_recorded_as_it_was_published(tmp_path, listener, capfd):
    record_dir = tmp_path / 'runs'
    node = InProcess(record_dir=str(record_dir), rate=200.0, duration=0.5, frame_id='odom',
                     waypoints=['rpy_deg(0, 0, 45)'])
    try:
        listener.wait_for_publishers()
        wait(lambda: all(p.get_subscription_count()
                         for p in node.node._publishers_by_topic.values()), 'matching')
        node.run_to_end(101)
        # A restart ends the run's bag; so does ~/stop.
        node.node.start_run()
        wait(lambda: len(listener.raw['pose']) >= 101 + 30, 'run 2 streaming')
        node.node.start_run()
        wait(lambda: len(listener.raw['pose']) >= 101 + 60, 'run 3 streaming')
        node.node.stop_run()
        values = node.node.values()
        time.sleep(0.3)
    finally:
        node.close()
    found = bags(record_dir)
    assert len(found) == 3
    recorded = [check_bag(bag, values) for bag in found]
    assert [len(raw['pose']) for raw in recorded][0] == 101
    for raw in recorded:
        assert len(raw['path']) == len(raw['markers']) == 1
        assert len(raw['pose']) == len(raw['orientation']) == len(raw['twist'])
    # Run by run, the bags hold exactly what the subscriber got, in the same order.
    received = listener.received()
    for topic in TYPES:
        assert [data for raw in recorded for data in raw[topic]] == received[topic], topic
    log = capfd.readouterr().err
    for number, (bag, raw) in enumerate(zip(found, recorded), 1):
        count = sum(len(items) for items in raw.values())
        assert f'mode once, recording to {bag}\n' in log
        assert f'run {number} recorded {count} messages in {bag}\n' in log
    assert [f'run {n} {why}' in log for n, why in ((1, 'completed'), (2, 'restarted'),
                                                   (3, 'stopped'))] == [True] * 3


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_mid_run_finish_the_bag_and_exit_0(tmp_path, listener, signum):
    process = launch('-p', f'record_dir:={tmp_path}', '-p', 'autostart:=true', '-p',
                     'mode:=loop', '-p', 'rate:=500.0', '-p', 'duration:=1.0')
    try:
        listener.wait_for_publishers()
        wait(lambda: len(listener.raw['pose']) >= 200, '200 poses')
    finally:
        status, log = end(process, signum)
    assert status == 0, log
    assert 'Traceback' not in log
    bag, = bags(tmp_path)
    raw = check_bag(bag, {'mode': 'loop', 'rate': 500.0, 'autostart': True})
    total = metadata_yaml(bag)['message_count']
    assert f'run 1 recorded {total} messages in {bag}' in log
    assert 'run 1 shut down' in log
    received = listener.received()
    # The subscriber came in after autostart and the signal cut it off: a slice of the bag.
    for topic in TYPES:
        assert received[topic] and slice_of(received[topic], raw[topic]), topic


# The node's program with a middleware teardown that never ends: rclpy shuts down, then
# try_shutdown waits for ever (as Fast DDS has, every thread on a lock).
HUNG_TEARDOWN = """
import sys, threading
import rclpy
shut_down = rclpy.try_shutdown
def hang(*args, **kwargs):
    shut_down(*args, **kwargs)
    threading.Event().wait()
rclpy.try_shutdown = hang
from orient_traj.ros import main
sys.argv[0] = 'orient_traj_node'
main.entry()
"""


def test_a_teardown_that_hangs_after_sigint_still_ends_the_process_and_the_bag_is_whole(
        tmp_path, listener):
    process = subprocess.Popen(
        [sys.executable, '-c', HUNG_TEARDOWN, '--ros-args', '-p', f'record_dir:={tmp_path}',
         '-p', 'autostart:=true', '-p', 'mode:=loop', '-p', 'rate:=500.0', '-p',
         'duration:=1.0'], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        listener.wait_for_publishers()
        wait(lambda: len(listener.raw['pose']) >= 200, '200 poses')
    finally:
        began = time.monotonic()
        status, log = end(process, signal.SIGINT)
        took = time.monotonic() - began
    assert status == 0, log
    # The run, its bag and the helpers end first (well under 1 s here); then the 1 s.
    assert 1.0 < took < 3.0, log
    cut = log.index('orient_traj: the process had not ended 1 s after its work: exiting now; '
                    'where each thread waited:\n')
    # faulthandler's stacks, the hung call among them.
    assert '", line 7 in hang\n' in log[cut:], log
    assert 'Traceback' not in log
    bag, = bags(tmp_path)
    check_bag(bag, {'mode': 'loop', 'rate': 500.0, 'autostart': True})
    total = metadata_yaml(bag)['message_count']
    assert f'run 1 recorded {total} messages in {bag}' in log
    assert log.index('run 1 shut down') < cut


def test_sigkill_mid_run_leaves_the_chunks_and_reindex_recovers_them(tmp_path, listener):
    process = launch('-p', f'record_dir:={tmp_path}', '-p', 'autostart:=true', '-p',
                     'mode:=loop', '-p', 'rate:=1000.0', '-p', 'duration:=1.0')
    try:
        listener.wait_for_publishers()
        wait(lambda: len(listener.raw['pose']) >= 800, '800 poses')
        poses = list(listener.raw['pose'])
    finally:
        process.kill()
        process.wait(timeout=10)
    bag, = bags(tmp_path)
    file = os.path.join(bag, os.path.basename(bag) + '_0.mcap')
    assert not os.path.exists(os.path.join(bag, 'metadata.yaml'))
    # mcap's own stream reader: messages record by record until the cut.
    readable = 0
    with open(file, 'rb') as stream:
        try:
            for record in StreamReader(stream).records:
                readable += isinstance(record, Message)
        except (McapError, EOFError, ValueError):
            pass
    assert readable > 0

    done = subprocess.run([str(BIN / 'orient-traj'), 'info', '--reindex', bag],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith('recovered ')
    raw = check_bag(bag, {'rate': 1000.0, 'mode': 'loop'})
    assert sum(len(items) for items in raw.values()) == readable
    # At most the last half second is lost: the last recorded pose is that close to the last
    # pose the subscriber had before the kill.
    assert stamp_ns('pose', raw['pose'][-1]) >= stamp_ns('pose', poses[-1]) - 500_000_000
    overlap = raw['pose'][raw['pose'].index(poses[0]):]
    assert overlap == poses[:len(overlap)]


def test_an_unwritable_record_dir_is_one_error_line_and_streaming_goes_on(
        tmp_path, listener, capfd):
    blocker = tmp_path / 'a_file'
    blocker.write_text('not a directory')
    node = InProcess(record_dir=str(blocker / 'runs'), rate=1000.0, duration=0.3)
    try:
        listener.wait_for_publishers()
        node.run_to_end(301)
        wait(lambda: all(len(listener.raw[t]) >= 301 for t in ('pose', 'orientation',
                                                               'twist')), 'every sample')
    finally:
        node.close()
    received = listener.received()
    for topic in ('pose', 'orientation', 'twist'):
        stamps = [stamp_ns(topic, data) for data in received[topic]]
        assert len(stamps) == 301, topic
        assert {stamps[i + 1] - stamps[i] for i in range(300)} == {1_000_000}, topic
    log = capfd.readouterr().err
    errors = [line for line in log.splitlines() if '[ERROR]' in line]
    assert len(errors) == 1 and 'Not a directory' in errors[0], log
    assert 'run 1 started: 301 samples at 1000 Hz over 0.3 s, mode once, not recording' in log
    assert 'run 1 recorded 0 messages in' in log and 'run 1 completed: 301 samples' in log


@pytest.fixture
def small_disk(tmp_path):
    mount_point = tmp_path / 'disk'
    mount_point.mkdir()
    made = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=256k', 'tmpfs',
                           str(mount_point)], capture_output=True)
    if made.returncode:
        pytest.skip('cannot mount a small tmpfs here (needs root)')
    yield mount_point
    subprocess.run(['umount', '-l', str(mount_point)], check=True)


def test_a_full_disk_keeps_earlier_bags_and_streaming(small_disk, listener, capfd):
    node = InProcess(record_dir=str(small_disk), rate=1000.0, duration=0.05)
    try:
        listener.wait_for_publishers()
        node.run_to_end(51)
        first, = bags(small_disk)
        values = node.node.values()
        sums = {name: hashlib.sha256(open(os.path.join(first, name), 'rb').read()).hexdigest()
                for name in os.listdir(first)}
        assert all(r.successful for r in node.node.set_parameters(
            [Parameter('duration', value=1.0)]))
        node.run_to_end(1001)
        wait(lambda: len(listener.raw['twist']) >= 51 + 1001, 'every sample')
    finally:
        node.close()
    assert [len(listener.raw[t]) for t in ('pose', 'orientation', 'twist')] == [1052] * 3
    log = capfd.readouterr().err
    errors = [line for line in log.splitlines() if '[ERROR]' in line]
    assert len(errors) == 1 and 'No space left on device' in errors[0], log
    assert sums == {name: hashlib.sha256(open(os.path.join(first, name), 'rb').read()
                                         ).hexdigest() for name in os.listdir(first)}
    check_bag(first, values)


def test_a_recorded_run_replays_with_the_same_bytes_and_stamps(tmp_path):
    original = Listener()
    process = launch('-p', f'record_dir:={tmp_path}', '-p', 'rate:=1000.0', '-p',
                     'duration:=0.3')
    try:
        original.wait_for_publishers()
        start = original.node.create_client(Trigger, '/orient_traj/start')
        wait(start.service_is_ready, '~/start')
        future = start.call_async(Trigger.Request())
        wait(future.done, 'the answer of ~/start')
        assert future.result().success
        wait(lambda: all(len(original.raw[t]) >= 301 for t in ('pose', 'orientation',
                                                               'twist')), 'every sample')
        wait(lambda: bags(tmp_path) and os.path.exists(
            os.path.join(bags(tmp_path)[0], 'metadata.yaml')), 'the closed bag')
    finally:
        status, log = end(process, signal.SIGINT)
        original.close()
    assert status == 0, log
    bag, = bags(tmp_path)
    sent = original.received()
    assert check_bag(bag, {'rate': 1000.0, 'duration': 0.3}) == sent

    replayed = Listener()
    try:
        done = subprocess.run([str(BIN / 'orient-traj'), 'replay', bag, '--report', '--wait',
                               '10'], capture_output=True, text=True, timeout=60)
        wait(lambda: all(len(replayed.raw[t]) >= len(sent[t]) for t in TYPES), 'the replay')
    finally:
        replayed.close()
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith('sent 905 of 905 messages on 5 topics')
    assert replayed.received() == sent
