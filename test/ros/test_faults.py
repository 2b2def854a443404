"""Faults: cut bags, a disk that fills mid-run, stalled and vanishing clients."""
import errno
import functools
import io
import os
import pathlib
import random
import struct
import subprocess
import sys
import tempfile
import threading
import time

from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped
from mcap.exceptions import McapError
from mcap.records import Message
from mcap.stream_reader import StreamReader
from nav_msgs.srv import GetPlan
import numpy as np
from orient_traj.bag import writer as bag_writer
from orient_traj.bag.reader import BagReader
from orient_traj.ros.node import OrientTrajNode
from orient_traj.ros.spinning import Spinner
import pytest
from rcl_interfaces.msg import Log
import rclpy
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger
from support import record_with_node, run_cli_batch, wait as support_wait

BIN = pathlib.Path(sys.executable).parent
CLI = str(BIN / 'orient-traj')
SEED = 20261212
CUTS = 20
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
STREAMED = (('pose', PoseStamped), ('orientation', QuaternionStamped), ('twist', TwistStamped))
# The commands under test, as `orient-traj CMD PATH ...` (replay sped up: the bag is 1.2 s).
COMMANDS = {'info': [], 'replay': ['--wait', '0', '--rate', '20', '--report'],
            'plot': ['-o', '{out}']}
# These cuts also run as the installed executable; all of them run through cli.main in one
# child per command (a plot is ~1 s of CPU, a launch of rclpy ~0.3 s).
EXECUTABLE_CUTS = (0, 7, 19)


# ---------------------------------------------------------------- cut bags

@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Record 1.2 s of the node at 200 Hz as a user runs it; return the bag directory."""
    return record_with_node(tmp_path_factory.mktemp('record'), 1.2, 200.0)


def readable_messages(data):
    """Count the messages an independent reader (mcap's StreamReader) gets from `data`."""
    count = 0
    try:
        for record in StreamReader(io.BytesIO(data), skip_magic=False).records:
            count += isinstance(record, Message)
    except (McapError, EOFError, ValueError, IndexError, struct.error):
        pass
    return count


@pytest.fixture(scope='module')
def cut_bags(recorded, tmp_path_factory):
    """Cut the bag's file at 20 seeded places; half as bag directories, half as bare files."""
    (mcap_file,) = recorded.glob('*_0.mcap')
    data = mcap_file.read_bytes()
    rng = random.Random(SEED)
    # A few cuts inside the header and schemas, the rest anywhere in the file.
    places = sorted([rng.randrange(0, 400) for _ in range(4)]
                    + [rng.randrange(400, len(data)) for _ in range(CUTS - 4)])
    root = tmp_path_factory.mktemp('cuts')
    cuts = []
    for i, place in enumerate(places):
        if i % 2:
            path = root / f'cut_{i}.mcap'
            path.write_bytes(data[:place])
        else:
            path = root / f'cut_{i}'
            path.mkdir()
            (path / f'cut_{i}_0.mcap').write_bytes(data[:place])
        cuts.append((path, place, readable_messages(data[:place])))
    return cuts


def _argv(command, path, out):
    return [command, str(path)] + [a.format(out=out) for a in COMMANDS[command]]


@pytest.fixture(scope='module')
def command_results(cut_bags, tmp_path_factory):
    """Run info, replay and plot on every cut: (status, stdout, stderr) by (command, cut)."""
    out = tmp_path_factory.mktemp('plots')
    keys = [(c, i) for c in COMMANDS for i in range(len(cut_bags))]
    results = {}

    def batch(command):
        mine = [k for k in keys if k[0] == command]
        argvs = [_argv(c, cut_bags[i][0], out / f'{c}_{i}') for c, i in mine]
        results.update(zip(mine, run_cli_batch(argvs)))

    def executable(command, i):
        done = subprocess.run([CLI] + _argv(command, cut_bags[i][0], out / f'exe_{command}_{i}'),
                              capture_output=True, text=True, timeout=60,
                              env=os.environ.copy())
        results[('exe', command, i)] = (done.returncode, done.stdout, done.stderr)

    threads = [threading.Thread(target=batch, args=(c,)) for c in COMMANDS]
    threads += [threading.Thread(target=executable, args=(c, i))
                for c in COMMANDS for i in EXECUTABLE_CUTS]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return results


def _check_answer(command, status, stdout, stderr, readable):
    """Assert the answer uses the readable prefix or refuses with one clear line."""
    both = stdout + stderr
    assert 'Traceback' not in both, both
    if status == 2:
        lines = stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f'orient-traj {command}: error: '), \
            stderr
        assert not stdout.strip()
        return
    assert status == 0, f'{command} exited {status}: {both}'
    if command == 'info':
        # Even a file cut before its first chunk has its header and schemas to show.
        assert f'Messages:          {readable}\n' in stdout, stdout
        assert 'was cut short' in stdout, stdout
        return
    assert readable > 0, f'{command} claimed success on a file with no readable message'
    if command == 'replay':
        assert f'sent {readable} of {readable} messages' in stdout, stdout
    else:
        assert all(os.path.getsize(p) > 0 for p in stdout.split()), stdout
        assert 'is truncated' in stderr and len(stderr.strip().splitlines()) == 1, stderr


@pytest.mark.parametrize('command', sorted(COMMANDS))
def test_cut_bags_use_the_readable_prefix_or_refuse_in_one_line(command, cut_bags,
                                                                command_results):
    answers = []
    for i, (path, place, readable) in enumerate(cut_bags):
        status, stdout, stderr = command_results[(command, i)]
        _check_answer(command, status, stdout, stderr, readable)
        answers.append(status)
        if i in EXECUTABLE_CUTS:
            exe = command_results[('exe', command, i)]
            _check_answer(command, *exe, readable)
            assert exe[0] == status
    # Both sides of the rule were exercised: some cuts are usable, some are not.
    assert 0 in answers and 2 in answers, answers


@pytest.mark.parametrize('command', [
    'info', 'plot', 'replay'])
def test_refusals_of_cut_files_say_they_are_cut(command, cut_bags, command_results):
    refused = [command_results[(command, i)][2] for i in range(len(cut_bags))
               if command_results[(command, i)][0] == 2]
    assert refused
    for line in refused:
        assert 'truncated' in line, line


def test_cuts_cover_every_part_of_the_file(cut_bags, recorded):
    (mcap_file,) = recorded.glob('*_0.mcap')
    size = mcap_file.stat().st_size
    places = [place for _, place, _ in cut_bags]
    readable = [n for _, _, n in cut_bags]
    total = BagReader(str(recorded)).message_count
    assert min(places) < 400 and max(places) > size * 3 // 4
    assert readable[0] == 0 and max(readable) <= total
    assert any(0 < n < total for n in readable)


# ---------------------------------------------------------------- the running node

@pytest.fixture(scope='module')
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


class Watcher:
    """A client node with a fast raw subscriber on every streamed topic and one on /rosout."""

    def __init__(self, name, namespace):
        self.node = rclpy.create_node(name)
        self.lock = threading.Lock()
        self.arrivals = {topic: [] for topic, _ in STREAMED}
        self.logs = []
        self.subscriptions = [
            self.node.create_subscription(msg_type, f'{namespace}/orient_traj/{topic}',
                                          self._keeper(topic), DEEP, raw=True)
            for topic, msg_type in STREAMED]
        self.node.create_subscription(Log, '/rosout', self._log, DEEP)
        executor = SingleThreadedExecutor()
        executor.add_node(self.node)
        self.spinner = Spinner(executor)

    def _keeper(self, topic):
        def keep(data):
            now = time.time_ns()
            with self.lock:
                self.arrivals[topic].append((now, data))
        return keep

    def _log(self, msg):
        with self.lock:
            self.logs.append(msg)

    def close(self):
        # Nothing may spin a node being destroyed (a crash, not an error: ros2/rclpy#663).
        self.spinner.stop()
        self.node.destroy_node()


wait = functools.partial(support_wait, timeout=15.0)


def spin_node(namespace, **overrides):
    node = OrientTrajNode(namespace=namespace, parameter_overrides=[
        Parameter(k, value=v) for k, v in overrides.items()])
    executor = MultiThreadedExecutor(num_threads=3)
    executor.add_node(node)
    return node, Spinner(executor)


def start(client_node, namespace):
    client = client_node.create_client(Trigger, f'{namespace}/orient_traj/start')
    wait(client.service_is_ready, '~/start')
    future = client.call_async(Trigger.Request())
    wait(future.done, "~/start's answer")
    assert future.result().success, future.result().message
    client_node.destroy_client(client)


def assert_on_schedule(watcher, samples, rate):
    """Every sample of the run on every topic, stamps exact, none far behind its stamp."""
    wait(lambda: all(len(watcher.arrivals[t]) >= samples for t, _ in STREAMED), 'the run')
    time.sleep(0.05)
    for topic, msg_type in STREAMED:
        with watcher.lock:
            got = list(watcher.arrivals[topic])
        assert len(got) == samples, topic
        stamps = np.array([_stamp(deserialize_message(d, msg_type)) for _, d in got])
        assert np.all(np.diff(stamps) == round(1e9 / rate)), topic
        # The node's clock is the system clock: arrival - stamp is the publish lateness
        # plus one local delivery. Tolerant (2 shared cores), yet a node held up by a
        # stalled peer for even one 0.2 s sleep would fail it.
        lateness = np.array([arrival for arrival, _ in got]) - stamps
        assert np.percentile(lateness, 50) < 20e6 and lateness.max() < 150e6, \
            (topic, np.percentile(lateness, [50, 99]) / 1e6, lateness.max() / 1e6)


def _stamp(msg):
    return msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec


class _FillingFile:
    """A file that takes `room` bytes, then fails every write as a full disk does."""

    def __init__(self, stream, room):
        self._stream, self._room = stream, room

    def write(self, data):
        if len(data) > self._room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), self._stream.name)
        self._room -= len(data)
        return self._stream.write(data)

    def __getattr__(self, name):
        return getattr(self._stream, name)


@pytest.fixture
def small_disk(request, tmp_path, monkeypatch):
    """Return a record_dir that fills after 96 KiB: a real tmpfs, or writes that fail."""
    if request.param == 'tmpfs':
        mount = tempfile.mkdtemp(dir=tmp_path)
        done = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=96k', 'tmpfs', mount],
                              capture_output=True, text=True)
        if done.returncode != 0:
            pytest.skip(f'cannot mount a small tmpfs here: {done.stderr.strip()}')
        yield mount
        subprocess.run(['umount', mount], check=True)
        return
    real_open = open

    def filling_open(path, mode='r', *args, **kwargs):
        stream = real_open(path, mode, *args, **kwargs)
        return _FillingFile(stream, 96 * 1024) if 'b' in mode and 'w' in mode else stream

    monkeypatch.setattr(bag_writer, 'open', filling_open, raising=False)
    yield str(tmp_path / 'record')


@pytest.mark.parametrize('small_disk', ['tmpfs', 'injected'], indirect=True)
def test_a_disk_that_fills_mid_run_is_logged_once_and_streaming_goes_on(ros, small_disk):
    namespace = '/full_disk'
    rate, duration = 200.0, 1.0
    samples = round(rate * duration) + 1
    node, spinner = spin_node(namespace, record_dir=small_disk, rate=rate, duration=duration)
    watcher = Watcher('full_disk_watcher', namespace)
    try:
        wait(lambda: all(s.get_publisher_count() for s in watcher.subscriptions), 'discovery')
        start(watcher.node, namespace)
        assert_on_schedule(watcher, samples, rate)
        wait(lambda: any('recorded' in m.msg for m in watcher.logs), 'the run-end line')
        with watcher.lock:
            errors = [m for m in watcher.logs if m.level == Log.ERROR]
            ended = [m for m in watcher.logs if 'recorded' in m.msg]
        assert len(errors) == 1, [m.msg for m in errors]
        line = errors[0].msg
        assert '\n' not in line and 'No space left on device' in line, line
        assert 'streaming goes on without recording' in line, line
        assert ended[0].level == Log.WARN and 'recording stopped at the error' in ended[0].msg
        (bag,) = pathlib.Path(small_disk).iterdir()
        reader = BagReader(str(bag))
        # What reached the disk before it filled is readable, and is a prefix of the run.
        assert reader.truncated and 0 < reader.message_count < 3 * samples + 2
    finally:
        watcher.close()
        spinner.stop()
        node.destroy_node()


def test_stalled_and_vanishing_clients_do_not_slow_the_node(ros):
    namespace = '/stalled'
    rate, duration = 200.0, 1.0
    samples = round(rate * duration) + 1
    node, spinner = spin_node(namespace, rate=rate, duration=duration)
    watcher = Watcher('stall_watcher', namespace)
    stalled = rclpy.create_node('stalled_client')
    vanishing = rclpy.create_node('vanishing_client')
    stalls = []
    for topic, msg_type in STREAMED:
        stalled.create_subscription(msg_type, f'{namespace}/orient_traj/{topic}',
                                    lambda msg: (stalls.append(1), time.sleep(0.2)), DEEP)
    vanish_subscriptions = [
        vanishing.create_subscription(msg_type, f'{namespace}/orient_traj/{topic}',
                                      lambda msg: None, DEEP)
        for topic, msg_type in STREAMED]
    others = []
    for client in (stalled, vanishing):
        other = SingleThreadedExecutor()
        other.add_node(client)
        others.append(Spinner(other))
    try:
        wait(lambda: all(s.get_publisher_count() for s in watcher.subscriptions
                         + vanish_subscriptions), 'discovery')
        plan_client = vanishing.create_client(GetPlan, f'{namespace}/orient_traj/plan')
        wait(plan_client.service_is_ready, '~/plan')
        start(watcher.node, namespace)
        # Clients that give up on ~/plan at once (a 1 ms timeout), then leave mid-run.
        for _ in range(20):
            future = plan_client.call_async(GetPlan.Request())
            time.sleep(0.001)
            future.cancel()
        time.sleep(0.4)
        others[1].stop()
        vanishing.destroy_node()
        assert_on_schedule(watcher, samples, rate)
        # The stalled client really was stalled: it took only a few of the samples.
        assert 0 < len(stalls) < samples
    finally:
        # stop() waits out a stalled callback's 0.2 s sleep; a second stop() is a no-op.
        for other in others:
            other.stop()
        watcher.close()
        stalled.destroy_node()
        spinner.stop()
        node.destroy_node()
