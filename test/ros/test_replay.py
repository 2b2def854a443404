"""Tests of orient_traj.ros.replay and the replay command: a bag replayed into subscribers."""
import signal
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Path
from orient_traj.bag.qos import qos_from_dict
from orient_traj.bag.reader import BagReader
from orient_traj.bag.recorder import Recorder
from orient_traj.cli.bag import replay_main
from orient_traj.ros.replay import CLOCK_RATE, replay
from orient_traj.ros.spinning import Spinner
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock

T0 = 1_765_533_600_000_000_000
QOS = QoSProfile(depth=10)
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
POSE, TWIST, PATH = '/orient_traj/pose', '/orient_traj/twist', '/orient_traj/path'
SAMPLES = 301  # 0.3 s at 1 kHz
SPAN = (SAMPLES - 1) / 1000
# A publisher sees a new subscriber a moment before that subscriber knows the publisher; a
# reader that does not know the writer yet drops what it sends. Tests that compare every
# message received wait this long after the match (replay's --delay), as a user would.
SETTLE = 0.3


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    record_dir = str(tmp_path_factory.mktemp('replay'))
    topics = [(POSE, 'geometry_msgs/msg/PoseStamped', QOS),
              (TWIST, 'geometry_msgs/msg/TwistStamped', QOS),
              (PATH, 'nav_msgs/msg/Path', LATCHED)]
    path = Path()
    with Recorder(record_dir, 'run', topics, {}, '0.1.0') as recorder:
        for i in range(SAMPLES):
            ns = T0 + i * 1_000_000
            pose = PoseStamped()
            pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(ns, 10 ** 9)
            pose.pose.orientation.z = i / SAMPLES
            twist = TwistStamped(header=pose.header)
            twist.twist.angular.z = float(i)
            recorder.write(POSE, serialize_message(pose), ns)
            recorder.write(TWIST, serialize_message(twist), ns)
            path.poses.append(pose)
            if i == 0:
                recorder.write(PATH, serialize_message(path), ns)
    reader = BagReader(recorder.path)
    recorded = {name: [(m.data, m.log_time) for m in reader.messages([name])]
                for name in reader.topics}
    return recorder.path, recorded


class Listener:
    """Raw subscriptions in their own context and executor thread."""

    def __init__(self, topics):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('replay_listener', context=self.context)
        self.received = {name: [] for name, _, _ in topics}
        self.counted = threading.Condition()
        for name, cls, qos in topics:
            self.node.create_subscription(cls, name, self._callback(name), qos, raw=True)
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self.node)
        self.spinner = Spinner(executor)

    def _callback(self, name):
        def store(data):
            with self.counted:
                self.received[name].append(data)
                self.counted.notify_all()
        return store

    def wait_for(self, name, count, timeout=5.0):
        with self.counted:
            return self.counted.wait_for(lambda: len(self.received[name]) >= count, timeout)

    def close(self):
        # Nothing may spin a node being destroyed (a crash, not an error: ros2/rclpy#663).
        self.spinner.stop()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def listen():
    made = []

    def make(topics):
        made.append(Listener(topics))
        return made[-1]
    yield make
    for listener in made:
        listener.close()


def test_same_bytes_same_stamps_recorded_qos(bag, listen):
    path, recorded = bag
    listener = listen([(POSE, PoseStamped, QoSProfile(depth=1000)),
                       (TWIST, TwistStamped, QoSProfile(depth=1000)),
                       (PATH, Path, LATCHED)])
    seen_qos = {}

    def inspect():
        for name in (POSE, PATH):
            infos = listener.node.get_publishers_info_by_topic(name)
            seen_qos[name] = [info.qos_profile for info in infos]

    result = replay(path, wait=5, delay=SETTLE, on_start=inspect)
    assert listener.wait_for(TWIST, SAMPLES)
    assert result.sent == result.scheduled == 2 * SAMPLES + 1 and result.acknowledged
    for name in (POSE, TWIST, PATH):
        assert listener.received[name] == [data for data, _ in recorded[name]]
    stamps = [deserialize_message(data, PoseStamped).header.stamp
              for data in listener.received[POSE]]
    assert [s.sec * 10 ** 9 + s.nanosec for s in stamps] == [t for _, t in recorded[POSE]]
    (path_qos,) = seen_qos[PATH]
    assert path_qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert path_qos.reliability == ReliabilityPolicy.RELIABLE
    assert seen_qos[POSE][0].durability == DurabilityPolicy.VOLATILE
    assert len(result.lateness_ns) == result.sent and result.lateness_ns.min() >= 0
    assert 'sent 603 of 603 messages on 3 topics' in result.report()


def test_topics_and_remap_choose_and_rename(bag, listen):
    path, recorded = bag
    listener = listen([('/elsewhere/pose', PoseStamped, QoSProfile(depth=1000)),
                       (POSE, PoseStamped, QoSProfile(depth=1000)),
                       (TWIST, TwistStamped, QoSProfile(depth=1000))])
    result = replay(path, topics=[POSE], remap={POSE: '/elsewhere/pose'}, wait=5, rate=3.0,
                    delay=SETTLE)
    assert result.topics == {POSE: '/elsewhere/pose'}
    assert listener.wait_for('/elsewhere/pose', SAMPLES)
    time.sleep(0.2)
    assert listener.received['/elsewhere/pose'] == [data for data, _ in recorded[POSE]]
    assert listener.received[POSE] == [] and listener.received[TWIST] == []


@pytest.mark.parametrize('rate', [0.5, 3.0])
def test_rate_scales_the_timeline(bag, rate):
    path, _ = bag
    started = []
    result = replay(path, topics=[POSE], wait=0, rate=rate,
                    on_start=lambda: started.append(time.monotonic()))
    elapsed = time.monotonic() - started[0]
    # Due times are absolute, so the replay cannot end before the last one.
    assert SPAN / rate <= elapsed < SPAN / rate + 0.5
    assert result.sent == SAMPLES


def test_loop_starts_again_until_stopped(bag, listen):
    path, recorded = bag
    listener = listen([(TWIST, TwistStamped, QoSProfile(depth=2000))])
    stop = threading.Event()
    watcher = threading.Thread(
        target=lambda: listener.wait_for(TWIST, SAMPLES + 50, 10) and stop.set())
    watcher.start()
    result = replay(path, topics=[TWIST], loop=True, stop=stop, wait=5, rate=2.0,
                    delay=SETTLE)
    watcher.join()
    first = [data for data, _ in recorded[TWIST]]
    assert listener.received[TWIST][:SAMPLES + 50] == first + first[:50]
    assert result.scheduled >= 2 * SAMPLES and result.sent >= SAMPLES + 50


def test_clock_publishes_the_bag_time(bag, listen):
    path, _ = bag
    best_effort = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    listener = listen([('/clock', Clock, best_effort), (POSE, PoseStamped, QOS)])
    # The wait covers the replayed topic only: /clock's subscriber gets time to match too.
    result = replay(path, topics=[POSE], clock=True, wait=5, delay=SETTLE)
    grid = list(range(T0, T0 + int(SPAN * 1e9) + 1, int(1e9 / CLOCK_RATE)))
    assert result.clock_sent == len(grid)
    listener.wait_for('/clock', len(grid), 2.0)
    ticks = [deserialize_message(data, Clock).clock for data in listener.received['/clock']]
    values = [t.sec * 10 ** 9 + t.nanosec for t in ticks]
    assert values == sorted(values) and set(values) <= set(grid)
    assert len(values) >= 0.8 * len(grid)


def test_start_offset_skips_and_delay_waits(bag, listen):
    path, recorded = bag
    listener = listen([(POSE, PoseStamped, QoSProfile(depth=1000))])
    begun = time.monotonic()
    result = replay(path, topics=[POSE], start_offset=0.2, delay=SETTLE, wait=5)
    expected = [data for data, t in recorded[POSE] if t >= T0 + 200_000_000]
    assert result.sent == len(expected) == 101
    assert time.monotonic() - begun >= SETTLE + 0.1
    assert listener.wait_for(POSE, len(expected))
    assert listener.received[POSE] == expected


def test_recorded_qos_entries_become_profiles():
    profile = qos_from_dict({
        'history': 'unknown', 'depth': 0, 'reliability': 'best_effort',
        'durability': 'transient_local', 'deadline': {'sec': 9223372036, 'nsec': 854775807},
        'lifespan': {'sec': 10, 'nsec': 0}, 'liveliness': 'automatic',
        'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
        'avoid_ros_namespace_conventions': False})
    assert profile.depth == 10 and profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert profile.lifespan.nanoseconds == 10 ** 10
    assert qos_from_dict({'history': 1, 'depth': 3, 'reliability': 2, 'durability': 2}).depth == 3


def _one_line_error(capsys, argv, fragment):
    assert replay_main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith('orient-traj replay: ')
    assert fragment in lines[0] and 'Traceback' not in captured.err


def test_command_reports_and_refuses_bad_input(bag, tmp_path, capsys):
    path, _ = bag
    assert replay_main([path, '--wait', '0', '--rate', '10', '--report']) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == 'sent 603 of 603 messages on 3 topics'
    assert out[1].startswith('lateness vs the recorded timeline: p50 ')
    not_bag = tmp_path / 'notes.mcap'
    not_bag.write_text('hello')
    _one_line_error(capsys, [str(not_bag)], 'not an MCAP file')
    with open(BagReader(path).files[0], 'rb') as stream:
        (tmp_path / 'cut.mcap').write_bytes(stream.read(30))
    _one_line_error(capsys, [str(tmp_path / 'cut.mcap')], 'truncated beyond use')
    _one_line_error(capsys, [path, '--rate', '-5'], 'rate: must be a finite number > 0, got -5.0')
    _one_line_error(capsys, [path, '--wait', 'soon'],
                    "wait: must be a finite number >= 0, got 'soon'")
    _one_line_error(capsys, [path, '--topics', '/nope'], 'topics: /nope is not in the bag')
    _one_line_error(capsys, [path, '--remap', 'a=b'], 'remap: must be FROM:=TO')
    _one_line_error(capsys, [path, '--start-offset', '9'], 'start-offset: must be within')
    _one_line_error(capsys, [path, '--bogus'], 'unrecognized arguments')


def test_sigterm_ends_a_looping_replay_cleanly(bag):
    path, _ = bag
    code = ('import sys; from orient_traj.cli.bag import replay_main; '
            'sys.exit(replay_main(sys.argv[1:]))')
    child = subprocess.Popen(
        [sys.executable, '-c', code, path, '--loop', '--wait', '0', '--report'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(1.5)
    child.send_signal(signal.SIGTERM)
    out, err = child.communicate(timeout=10)
    assert child.returncode == 0, err
    assert out.startswith('sent ') and 'lateness vs the recorded timeline' in out
    assert int(out.split()[1]) > 2 * SAMPLES
