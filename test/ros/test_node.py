"""The ROS node in-process: parameters, streaming, modes and services."""
from fractions import Fraction
import threading
import time

from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
import numpy as np
import orient_traj as ot
from orient_traj.ros import messages, parameters, streamer
from orient_traj.ros.messages import Schedule
from orient_traj.ros.node import LATCHED_QOS, OrientTrajNode
from orient_traj.ros.parameters import StartupError
from orient_traj.ros.spinning import Spinner
from orient_traj.ros.streamer import RunError
import pytest
from rcl_interfaces.msg import ParameterType
import rclpy
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from scipy.spatial.transform import Rotation
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

GOAL_TEXT = 'euler_WUW(0, 2.3562, -pi/2)'
# The paper's Table 1 goal, independently: intrinsic z-x-z.
GOAL = Rotation.from_euler('ZXZ', [0.0, 2.3562, -np.pi / 2]).as_quat()
STREAMED = (('pose', PoseStamped), ('orientation', QuaternionStamped),
            ('twist', TwistStamped))
DEEP = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE)
# The paper's deliberately non-orthonormal Table 1 matrix.
PAPER_MATRIX = 'matrix(0, 1, 0, 0.7071068, 1, -0.7071068, -0.7071068, 0, -0.7071068)'


@pytest.fixture(scope='module', autouse=True)
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


def same_rotation(q, r, atol=1e-9):
    """Return whether unit quaternions q and r (x, y, z, w) are the same rotation."""
    return abs(abs(float(np.dot(q, r))) - 1.0) < atol


def parameter_request():
    """Return a GetPlan request whose start and goal stand for the parameters (w = 0 too)."""
    request = GetPlan.Request()
    request.start.pose.orientation.w = request.goal.pose.orientation.w = 0.0
    return request


def nanoseconds(header):
    return header.stamp.sec * 10**9 + header.stamp.nanosec


class Harness:
    """A node under test, a client node subscribed to everything, and an executor thread."""

    count = 0

    def __init__(self, **overrides):
        Harness.count += 1
        self.node = OrientTrajNode(parameter_overrides=[
            Parameter(name, value=value) for name, value in overrides.items()])
        self.client = rclpy.create_node(f'test_client_{Harness.count}')
        self.raw = {topic: [] for topic, _ in STREAMED}
        self.lock = threading.Lock()
        self.subscriptions = [
            self.client.create_subscription(msg_type, f'/orient_traj/{topic}',
                                            self._receiver(topic), DEEP, raw=True)
            for topic, msg_type in STREAMED]
        self.latched = {'path': [], 'markers': []}
        self.subscribe_latched()
        # The node spins as main() spins it; the client on its own, as another process would.
        executors = [MultiThreadedExecutor(num_threads=3), SingleThreadedExecutor()]
        executors[0].add_node(self.node)
        executors[1].add_node(self.client)
        self.spinners = [Spinner(e) for e in executors]
        self.wait(lambda: all(s.get_publisher_count() for s in self.subscriptions),
                  'discovery')

    def _receiver(self, topic):
        def callback(data):
            with self.lock:
                self.raw[topic].append(data)
        return callback

    def subscribe_latched(self):
        """Subscribe (again) to ~/path and ~/markers with transient-local QoS."""
        for topic, msg_type in (('path', Path), ('markers', MarkerArray)):
            self.client.create_subscription(
                msg_type, f'/orient_traj/{topic}',
                lambda msg, topic=topic: self.latched[topic].append(msg), LATCHED_QOS)

    def wait(self, condition, what, timeout=10.0):
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            time.sleep(0.01)

    def call(self, srv_type, name, request):
        client = self.client.create_client(srv_type, f'/orient_traj/{name}')
        self.wait(client.service_is_ready, name)
        future = client.call_async(request)
        self.wait(future.done, f'the answer of {name}')
        self.client.destroy_client(client)
        return future.result()

    def start(self):
        answer = self.call(Trigger, 'start', Trigger.Request())
        assert answer.success, answer.message
        return answer

    def received(self, topic):
        msg_type = dict(STREAMED)[topic]
        with self.lock:
            data = list(self.raw[topic])
        return [deserialize_message(d, msg_type) for d in data]

    def count_of(self, topic):
        with self.lock:
            return len(self.raw[topic])

    def clear(self):
        with self.lock:
            for data in self.raw.values():
                data.clear()
        for msgs in self.latched.values():
            msgs.clear()

    def run_once(self, samples):
        """Start a run and wait for all of its `samples` on every topic."""
        self.clear()
        self.start()
        self.wait(lambda: all(self.count_of(t) >= samples for t, _ in STREAMED), 'samples')
        time.sleep(0.05)
        return {topic: self.received(topic) for topic, _ in STREAMED}

    def settled(self, topic='pose', quiet=0.3):
        """Wait until nothing more arrives on `topic` for `quiet` seconds; return the count."""
        count = -1
        while count != self.count_of(topic):
            count = self.count_of(topic)
            time.sleep(quiet)
        return count

    def close(self):
        # Nothing may spin a node being destroyed (a crash, not an error: ros2/rclpy#663).
        for spinner in self.spinners:
            spinner.stop()
        self.node.destroy_node()
        self.client.destroy_node()


@pytest.fixture
def harness(request):
    made = []

    def make(**overrides):
        made.append(Harness(**overrides))
        return made[-1]
    yield make
    for h in made:
        h.close()


def expected_stamps(start_ns, rate, count, first=0):
    """Stamps start + i/rate, rounded to the ns, by exact rational arithmetic."""
    period = Fraction(10**9) / Fraction(rate).limit_denominator(10**6)
    return [start_ns + round(i * period) for i in range(first, first + count)]


def check_run(h, run, values, count):
    """Everything one completed 'once' run must satisfy."""
    traj = ot.plan(values.get('start', 'quaternion(0, 0, 0, 1)'),
                   values.get('goal', GOAL_TEXT), duration=values['duration'],
                   rate=values['rate'], method=values.get('method', 'slerp'),
                   profile=values.get('profile', 'linear'),
                   waypoints=values.get('waypoints', ()))
    poses, orientations, twists = run['pose'], run['orientation'], run['twist']
    assert len(poses) == len(orientations) == len(twists) == count == len(traj.t)
    start_ns = nanoseconds(poses[0].header)
    for msgs in run.values():
        assert [nanoseconds(m.header) for m in msgs] == expected_stamps(
            start_ns, values['rate'], count)
        assert {m.header.frame_id for m in msgs} == {values.get('frame_id', 'world')}
    quats = np.array([[o.quaternion.x, o.quaternion.y, o.quaternion.z, o.quaternion.w]
                      for o in orientations])
    pose_quats = np.array([[p.pose.orientation.x, p.pose.orientation.y,
                            p.pose.orientation.z, p.pose.orientation.w] for p in poses])
    np.testing.assert_array_equal(quats, pose_quats)
    np.testing.assert_allclose(quats, traj.quaternions, atol=1e-12)
    omega = np.array([[t.twist.angular.x, t.twist.angular.y, t.twist.angular.z]
                      for t in twists])
    np.testing.assert_allclose(omega, traj.angular_velocity, atol=1e-12)
    return quats, omega, start_ns


# -- parameters -----------------------------------------------------------------------

def test_every_parameter_is_declared_with_a_descriptor(harness):
    h = harness()
    names = parameters.NAMES
    assert set(names) >= {'start', 'goal', 'waypoints', 'method', 'profile', 'duration',
                          'rate', 'frame_id', 'mode', 'autostart', 'record_dir', 'euler_seq',
                          'orthonormalize', 'max_velocity', 'max_acceleration'}
    descriptors = dict(zip(names, h.node.describe_parameters(list(names))))
    for name, d in descriptors.items():
        assert d.description, name
        assert d.type != ParameterType.PARAMETER_NOT_SET, name
    assert descriptors['waypoints'].type == ParameterType.PARAMETER_STRING_ARRAY
    assert h.node.get_parameter('waypoints').value == []
    for name in ('rate', 'duration'):
        assert descriptors[name].floating_point_range[0].to_value > 0
    for name, words in (('method', ot.METHODS), ('profile', ot.PROFILES),
                        ('mode', ('once', 'loop', 'pingpong'))):
        assert all(w in descriptors[name].additional_constraints for w in words)
    assert h.node.get_parameter('goal').value == GOAL_TEXT


def test_integers_and_empty_lists_take_the_declared_type(harness):
    h = harness(rate=50, duration=1)
    assert h.node.get_parameter('rate').type_ == Parameter.Type.DOUBLE
    assert h.node.get_parameter('rate').value == 50.0
    assert h.node.set_parameters([Parameter('duration', value=2)])[0].successful
    assert h.node.get_parameter('duration').value == 2.0
    assert h.node.set_parameters([Parameter('waypoints', value=['rpy(0, 0, 1)'])])[0].successful
    assert h.node.set_parameters([Parameter('waypoints', value=[])])[0].successful
    assert h.node.get_parameter('waypoints').value == []


BAD_PARAMETERS = [
    ([('rate', -5.0)], 'rate'),
    ([('rate', 0.0)], 'rate'),
    ([('rate', 'fast')], "rate: must be a double (e.g. 3.0): 'fast'"),
    ([('duration', 1.0), ('autostart', 'yes')], "autostart: must be a bool (true/false): 'yes'"),
    ([('rate', -5.0)], 'rate: must be within [0, 10000]: -5.0'),
    ([('duration', float('nan'))], 'duration'),
    ([('goal', 'foo(1)')], 'goal'),
    ([('start', 'quaternion(0, 0, 0, 0)')], 'start'),
    ([('goal', PAPER_MATRIX)], 'goal'),
    ([('waypoints', ['rpy(0, 0, 1)', 'rpy(1, 2)'])], 'waypoints[1]'),
    ([('method', 'bspline')], 'method'),
    ([('profile', 'jerky')], 'profile'),
    ([('mode', 'bounce')], 'mode'),
    ([('frame_id', '')], 'frame_id'),
    ([('duration', 1000.0), ('rate', 1e4)], 'samples'),
    ([('duration', 0.2), ('goal', 'rpy(1, 2, three)')], 'goal'),  # atomic: duration kept
]


def test_bad_parameters_are_refused_atomically_and_the_node_keeps_streaming(harness):
    h = harness(duration=0.1, rate=100.0)
    before = h.node.values()
    for changes, named in BAD_PARAMETERS:
        result = h.node.set_parameters_atomically(
            [Parameter(name, value=value) for name, value in changes])
        assert not result.successful, changes
        assert named in result.reason, (changes, result.reason)
        assert '\n' not in result.reason
        assert h.node.values() == before, changes
    run = h.run_once(11)
    check_run(h, run, before, 11)


def test_refused_types_leave_the_descriptors_static_and_typed(harness):
    h = harness(duration=0.1, rate=100.0)
    for name, value in (('rate', 'fast'), ('waypoints', 'rpy(0, 0, 1)'), ('autostart', 2.0)):
        assert not h.node.set_parameters([Parameter(name, value=value)])[0].successful
    described = dict(zip(('rate', 'waypoints', 'autostart'),
                         h.node.describe_parameters(['rate', 'waypoints', 'autostart'])))
    assert described['rate'].type == ParameterType.PARAMETER_DOUBLE
    assert described['rate'].floating_point_range[0].to_value == parameters.MAX_RATE
    assert described['waypoints'].type == ParameterType.PARAMETER_STRING_ARRAY
    assert described['autostart'].type == ParameterType.PARAMETER_BOOL
    # rclpy's own check still stands behind ours, for a name rclpy declared itself.
    assert not h.node.set_parameters([Parameter('use_sim_time', value='no')])[0].successful


@pytest.mark.parametrize('name, value, said', [
    ('spead', 5.0, 'spead: is not a parameter of orient_traj (its parameters: start, goal, '),
    ('goal.quaternion', [0, 0, 0, 1], 'goal.quaternion: is not a parameter of orient_traj '
     '(orientation text is one string in the call form: goal: quaternion(0, 0, 0, 1)): '
     '[0, 0, 0, 1]'),
])
def test_unknown_overrides_are_refused_at_launch(name, value, said):
    with pytest.raises(StartupError) as refused:
        OrientTrajNode(parameter_overrides=[Parameter(name, value=value)])
    assert str(refused.value).startswith('invalid parameters: ' + said), str(refused.value)


def test_unknown_names_shared_with_every_node_are_logged_not_refused(capfd):
    node = OrientTrajNode(shared={'robot_radius', 'goal.quaternion'}, parameter_overrides=[
        Parameter('robot_radius', value=0.3)])
    node.destroy_node()
    assert 'ignored (from a section for every node): robot_radius: is not a parameter of ' \
        'orient_traj' in capfd.readouterr().err
    # A mistyped orientation is refused wherever it comes from: it would run the default.
    with pytest.raises(StartupError, match='goal.quaternion: is not a parameter'):
        OrientTrajNode(shared={'goal.quaternion'}, parameter_overrides=[
            Parameter('goal.quaternion', value=[0, 0, 0, 1])])


def test_a_destroyed_node_starts_no_run():
    node = OrientTrajNode(parameter_overrides=[Parameter('duration', value=0.1)])
    node.destroy_node()
    with pytest.raises(RunError, match='shutting down'):
        node.start_run()


def test_the_paper_matrix_is_projected_with_orthonormalize_and_it_is_logged(harness, capfd):
    h = harness(duration=0.1, rate=100.0)
    result = h.node.set_parameters_atomically([Parameter('orthonormalize', value=True),
                                               Parameter('goal', value=PAPER_MATRIX)])
    assert result.successful, result.reason
    time.sleep(0.1)
    logged = [line for line in capfd.readouterr().err.splitlines() if 'goal: matrix' in line]
    assert len(logged) == 1 and '[WARN]' in logged[0], logged
    run = h.run_once(11)
    o = run['orientation'][-1].quaternion
    u, _, vt = np.linalg.svd(np.array(PAPER_MATRIX[7:-1].split(', '), float).reshape(3, 3))
    assert same_rotation([o.x, o.y, o.z, o.w], Rotation.from_matrix(u @ vt).as_quat())


# -- streaming ------------------------------------------------------------------------

def test_a_once_run_streams_every_sample_stamped_exactly(harness):
    values = {'duration': 0.3, 'rate': 100.0, 'frame_id': 'base'}
    h = harness(**values)
    run = h.run_once(31)
    quats, omega, start_ns = check_run(h, run, values, 31)
    assert same_rotation(quats[0], [0.0, 0.0, 0.0, 1.0])
    assert same_rotation(quats[-1], GOAL, atol=1e-12)
    # The goal is reached by a constant slerp: ω = rotation vector / duration.
    rotvec = (Rotation.from_quat(GOAL)).as_rotvec()
    np.testing.assert_allclose(omega, np.tile(rotvec / 0.3, (31, 1)), atol=1e-9)
    h.wait(lambda: h.latched['path'] and h.latched['markers'], 'path and markers')
    path = h.latched['path'][-1]
    assert [nanoseconds(p.header) for p in path.poses] == expected_stamps(start_ns, 100.0, 31)
    assert nanoseconds(path.header) == start_ns and path.header.frame_id == 'base'
    np.testing.assert_allclose([[p.pose.orientation.x, p.pose.orientation.y,
                                 p.pose.orientation.z, p.pose.orientation.w]
                                for p in path.poses], quats, atol=1e-15)
    time.sleep(0.1)
    assert h.count_of('pose') == 31, 'a once run publishes nothing after the goal'


def test_a_run_held_up_sends_its_backlog_paced_not_in_one_burst(harness):
    # The middleware once held a write for 300 ms here (bench/load.py): sample 50's
    # publish is held as long, and the 300 samples due meanwhile must follow in bursts of
    # BURST at CATCH_UP times the rate, each with its own stamp, none lost.
    rate, hold_s, held_at = 1000.0, 0.3, 50
    values = {'duration': 1.0, 'rate': rate}
    h = harness(**values)
    sent, publish = [], h.node._publish

    def held_publish(topic, data, stamp_ns):
        if topic == 'pose':
            if len(sent) == held_at:
                time.sleep(hold_s)
            sent.append(time.monotonic_ns())
        publish(topic, data, stamp_ns)
    h.node._publish = held_publish
    run = h.run_once(1001)
    _, _, start_ns = check_run(h, run, values, 1001)

    sent = np.array(sent)
    after = sent[held_at + 1:]
    burst, pace_ns = streamer.BURST, 1e9 * streamer.BURST / (streamer.CATCH_UP * rate)
    # At most two bursts in any pause: without pacing, the whole backlog left within ~10 ms.
    in_window = np.searchsorted(after, after + pace_ns * 0.9) - np.arange(len(after))
    assert in_window.max() <= 2 * burst
    # ... and at CATCH_UP x the rate, the backlog (hold_s * rate samples) is gone after
    # about hold_s / (CATCH_UP - 1); by five times that (a clean-clone run on two busy cores
    # was still catching up, in bursts, at three times), samples leave on schedule again,
    # well before the run's end.
    caught_up = sent[held_at] + 5 * 1e9 * hold_s / (streamer.CATCH_UP - 1)
    assert caught_up < sent[-1] - 0.1e9
    on_time = sent - (start_ns + np.arange(1001) * 1e9 / rate)  # the node's clock is
    # the system clock and sent is monotonic: compare lateness with the first sample's.
    lateness = on_time - on_time[0]
    assert lateness[held_at + 1] > 0.8 * hold_s * 1e9
    assert np.all(lateness[sent > caught_up] < 20e6)


def test_a_late_subscriber_still_gets_path_and_markers(harness):
    h = harness(duration=0.2, rate=50.0)
    h.run_once(11)
    h.subscribe_latched()
    h.wait(lambda: len(h.latched['path']) >= 2 and len(h.latched['markers']) >= 2, 'latched')
    markers = {(m.ns, m.id): m for m in h.latched['markers'][-1].markers}
    assert h.latched['markers'][-1].markers[0].action == Marker.DELETEALL
    assert markers[('sphere', 0)].type == Marker.SPHERE
    assert markers[('sphere', 0)].scale.x == 2.0
    quats = ot.plan('quaternion(0, 0, 0, 1)', GOAL_TEXT, duration=0.2, rate=50.0).quaternions
    for axis in range(3):
        trace = markers[('trace', axis)]
        points = np.array([[p.x, p.y, p.z] for p in trace.points])
        np.testing.assert_allclose(points, Rotation.from_quat(quats).apply(np.eye(3)[axis]),
                                   atol=1e-12)
    frames = markers[('frames', 0)]
    tips = np.array([[p.x, p.y, p.z] for p in frames.points])[1::2]
    np.testing.assert_allclose(tips[-3:], Rotation.from_quat(GOAL).as_matrix().T, atol=1e-9)
    assert len(h.latched['path'][-1].poses) == 11


@pytest.mark.parametrize('frame_id, points', [('world', 250), ('a/longer_frame', 7), ('', 2)])
def test_a_sphere_view_is_the_markers_of_each_plan_it_is_given(frame_id, points):
    """One serialized layout, written over: the markers themselves, plan after plan."""
    view = messages.SphereView(frame_id, points)
    for seed in range(3):
        quats = Rotation.random(points, random_state=seed).as_quat()
        stamp = 1_765_533_600_123_456_789 + seed
        got = deserialize_message(view.stamped(quats, stamp), MarkerArray)
        # Through CDR too: its float32 colours are rounded there.
        want = deserialize_message(serialize_message(
            messages.markers(frame_id, stamp, quats, max_points=points)), MarkerArray)
        assert got == want
        # And the tips are the rotated axes themselves (an oracle besides markers).
        trace = {m.id: m for m in got.markers if m.ns == 'trace'}
        for axis in range(3):
            tips = np.array([[p.x, p.y, p.z] for p in trace[axis].points])
            np.testing.assert_allclose(tips, Rotation.from_quat(quats).apply(np.eye(3)[axis]),
                                       atol=1e-12)


def test_loop_restarts_from_the_start_on_the_same_schedule(harness):
    h = harness(duration=0.05, rate=100.0, mode='loop')
    h.start()
    h.wait(lambda: h.count_of('orientation') >= 20, 'two loops')
    assert 'stopped' in h.call(Trigger, 'stop', Trigger.Request()).message
    h.settled('orientation')
    got = h.received('orientation')
    stamps = [nanoseconds(m.header) for m in got]
    assert stamps == expected_stamps(stamps[0], 100.0, len(got))
    quats = ot.plan('quaternion(0, 0, 0, 1)', GOAL_TEXT, duration=0.05, rate=100.0).quaternions
    for j, msg in enumerate(got):
        q = msg.quaternion
        np.testing.assert_allclose([q.x, q.y, q.z, q.w], quats[j % 6], atol=1e-12)


def test_pingpong_goes_back_to_the_start_with_negated_twist(harness):
    h = harness(duration=0.05, rate=100.0, mode='pingpong')
    h.start()
    h.wait(lambda: h.count_of('twist') >= 18, 'three legs')
    h.call(Trigger, 'stop', Trigger.Request())
    h.settled('orientation')
    traj = ot.plan('quaternion(0, 0, 0, 1)', GOAL_TEXT, duration=0.05, rate=100.0)
    order = np.r_[np.arange(6), np.arange(6)[::-1], np.arange(6)]
    sign = np.r_[np.ones(6), -np.ones(6), np.ones(6)]
    got = h.received('orientation')[:18]
    np.testing.assert_allclose([[m.quaternion.x, m.quaternion.y, m.quaternion.z,
                                 m.quaternion.w] for m in got], traj.quaternions[order],
                               atol=1e-12)
    twists = h.received('twist')[:18]
    np.testing.assert_allclose([[m.twist.angular.x, m.twist.angular.y, m.twist.angular.z]
                                for m in twists],
                               traj.angular_velocity[order] * sign[:, None], atol=1e-12)


def test_stop_ends_a_run_and_start_during_it_follows_on_from_where_it_is(harness):
    """~/start during a run no longer jumps back to start: one stream, on one grid."""
    h = harness(duration=5.0, rate=100.0)
    assert h.call(Trigger, 'stop', Trigger.Request()).message == 'no run in progress'
    h.start()
    # 20 samples in, a jump back to the start would turn about 0.1 rad in one step.
    h.wait(lambda: h.node._run.published >= 20, 'the first run')
    answer = h.call(Trigger, 'start', Trigger.Request())
    assert answer.success and answer.message.startswith('run 1 follows '), answer.message
    h.wait(lambda: h.node._run.published >= 60, 'the run going on')
    answer = h.call(Trigger, 'stop', Trigger.Request())
    assert answer.success and answer.message.startswith('run 1 stopped after ')
    published = int(answer.message.split()[-2])
    count = h.settled()
    assert count == published
    stamps = [nanoseconds(m.header) for m in h.received('pose')]
    assert stamps == expected_stamps(stamps[0], 100.0, count)
    o = h.received('pose')[0].pose.orientation
    assert same_rotation([o.x, o.y, o.z, o.w], [0.0, 0.0, 0.0, 1.0])
    quats = np.array([[m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
                       m.pose.orientation.w] for m in h.received('pose')])
    # No jump: each step turns less than the run's largest rate allows in one period.
    steps = 2 * np.arccos(np.clip(np.abs(np.sum(quats[1:] * quats[:-1], axis=1)), 0, 1))
    assert steps.max() < 0.05


def test_use_sim_time_stamps_follow_the_clock(harness):
    h = harness(duration=0.1, rate=100.0, use_sim_time=True)
    clock = h.client.create_publisher(Clock, '/clock', 10)
    h.wait(lambda: clock.get_subscription_count() > 0, '/clock subscriber')
    sim = 1000 * 10**9

    def tick(ns):
        clock.publish(Clock(clock=messages.stamp(ns)))

    answer = h.call(Trigger, 'start', Trigger.Request())
    assert not answer.success and 'no /clock' in answer.message
    tick(sim)
    h.wait(lambda: h.node.get_clock().now().nanoseconds == sim, 'sim time')
    h.start()
    time.sleep(0.2)
    assert h.count_of('pose') == 0, 'nothing before simulated time reaches the run start'
    for step in range(1, 40):
        tick(sim + step * 5 * 10**6)
        time.sleep(0.005)
    h.wait(lambda: h.count_of('pose') >= 11, 'the simulated run')
    stamps = [nanoseconds(m.header) for m in h.received('pose')]
    assert stamps == expected_stamps(stamps[0], 100.0, 11)
    assert sim < stamps[0] <= sim + 10**8


def test_a_goal_is_followed_mid_run_on_a_simulated_clock_a_hundred_times_as_fast(harness):
    # Its plan is offered on the simulated clock, for a sample still to come there: the
    # run switches to it mid-run.
    h = harness(duration=600.0, rate=10.0, use_sim_time=True)
    # A node is made once its planner process of goals has started (imported numpy): a
    # goal right after is planned at once.
    assert h.node._follower._planner._ready
    clock = h.client.create_publisher(Clock, '/clock', 10)
    goals = h.client.create_publisher(PoseStamped, '/orient_traj/goal', 10)
    h.wait(lambda: clock.get_subscription_count() > 0 and goals.get_subscription_count() > 0,
           '/clock and ~/goal subscribers')
    sim = 1000 * 10**9
    clock.publish(Clock(clock=messages.stamp(sim)))
    h.wait(lambda: h.node.get_clock().now().nanoseconds == sim, 'sim time')
    h.start()
    stop = threading.Event()

    def ticking():
        # A hundred simulated seconds a second, however late the ticks: the 600 s run (a
        # sample each 1 ms of wall time) takes 6 s, time for the planner to retry on a
        # loaded machine (where its first offers can come too late for their samples).
        began = time.monotonic_ns()
        while not stop.wait(0.002):
            clock.publish(Clock(clock=messages.stamp(sim + 100 * (time.monotonic_ns() - began))))

    ticker = threading.Thread(target=ticking, daemon=True)
    ticker.start()
    try:
        h.wait(lambda: h.count_of('pose') >= 10, 'the simulated run')
        goal = PoseStamped()
        goal.pose.orientation.x, goal.pose.orientation.w = 0.6, 0.8
        goals.publish(goal)
        run = h.node._run
        h.wait(lambda: run.end is not None, 'the run to end')
    finally:
        stop.set()
        ticker.join()
    assert run.end == 'completed'
    assert run.retargets >= 1, 'the goal was not followed while the run streamed'


def test_autostart_on_sim_time_waits_for_the_clock(harness):
    h = harness(duration=0.05, rate=100.0, use_sim_time=True, autostart=True)
    clock = h.client.create_publisher(Clock, '/clock', 10)
    h.wait(lambda: clock.get_subscription_count() > 0, '/clock subscriber')
    time.sleep(0.1)
    assert h.node._run is None
    sim = 50 * 10**9
    for step in range(30):
        clock.publish(Clock(clock=messages.stamp(sim + step * 5 * 10**6)))
        time.sleep(0.005)
    h.wait(lambda: h.count_of('pose') >= 6, 'the autostarted run')
    stamps = [nanoseconds(m.header) for m in h.received('pose')]
    assert stamps == expected_stamps(stamps[0], 100.0, 6) and stamps[0] > sim


# -- the plan service -----------------------------------------------------------------

def test_plan_with_zero_quaternions_uses_the_parameters(harness):
    h = harness(duration=0.99, rate=100.0, method='squad',
                waypoints=['rpy_deg(0, 0, 90)'])
    path = h.call(GetPlan, 'plan', parameter_request()).plan
    traj = ot.plan('quaternion(0, 0, 0, 1)', GOAL_TEXT, duration=0.99, rate=100.0,
                   method='squad', waypoints=['rpy_deg(0, 0, 90)'])
    assert len(path.poses) == 100
    np.testing.assert_allclose([[p.pose.orientation.x, p.pose.orientation.y,
                                 p.pose.orientation.z, p.pose.orientation.w]
                                for p in path.poses], traj.quaternions, atol=1e-15)
    stamps = np.array([nanoseconds(p.header) for p in path.poses])
    assert stamps[0] == nanoseconds(path.header)
    assert set(np.diff(stamps)) == {10**7}
    assert h.count_of('pose') == 0, '~/plan does not stream'


def test_plan_with_given_poses(harness):
    h = harness(duration=1.0, rate=10.0)
    request = GetPlan.Request()
    start = Rotation.from_euler('xyz', [0.1, -0.2, 0.3]).as_quat()
    goal = Rotation.from_euler('xyz', [1.0, 0.5, -2.0]).as_quat()
    for pose, q, xyz in ((request.start.pose, start, (1.0, 2.0, 3.0)),
                         (request.goal.pose, goal, (2.0, 0.0, 5.0))):
        pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = q
        pose.position.x, pose.position.y, pose.position.z = xyz
    path = h.call(GetPlan, 'plan', request).plan
    assert len(path.poses) == 11
    first, last = path.poses[0].pose, path.poses[-1].pose
    assert same_rotation([first.orientation.x, first.orientation.y, first.orientation.z,
                          first.orientation.w], start)
    assert same_rotation([last.orientation.x, last.orientation.y, last.orientation.z,
                          last.orientation.w], goal)
    positions = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                          for p in path.poses])
    np.testing.assert_allclose(positions, np.linspace([1.0, 2.0, 3.0], [2.0, 0.0, 5.0], 11),
                               atol=1e-12)
    # Only the goal given: the start comes from the parameter (identity, at the origin).
    request.start.pose.orientation.w = 0.0
    request.start.pose.orientation.x = request.start.pose.orientation.y = 0.0
    request.start.pose.orientation.z = 0.0
    path = h.call(GetPlan, 'plan', request).plan
    assert same_rotation([path.poses[0].pose.orientation.x, path.poses[0].pose.orientation.y,
                          path.poses[0].pose.orientation.z, path.poses[0].pose.orientation.w],
                         [0.0, 0.0, 0.0, 1.0])
    assert path.poses[0].pose.position.x == 0.0 and path.poses[-1].pose.position.z == 5.0


BAD_REQUESTS = [
    ('start', (0.0, 0.0, 0.0, 2.0)),
    ('goal', (0.5, 0.0, 0.0, 0.5)),
    ('start', (float('nan'), 0.0, 0.0, 1.0)),
    ('goal', (float('inf'), 0.0, 0.0, 1.0)),
]


def test_bad_plan_requests_get_an_empty_path_and_a_logged_reason(harness, capfd):
    h = harness(duration=0.1, rate=100.0)
    for end, q in BAD_REQUESTS:
        request = parameter_request()
        o = getattr(request, end).pose.orientation
        o.x, o.y, o.z, o.w = q
        path = h.call(GetPlan, 'plan', request).plan
        assert path.poses == [] and path.header.frame_id == 'world'
    time.sleep(0.1)
    logged = [line for line in capfd.readouterr().err.splitlines() if '~/plan refused' in line]
    assert len(logged) == len(BAD_REQUESTS)
    for line, (end, _) in zip(logged, BAD_REQUESTS):
        assert f'~/plan refused: {end}' in line, line
    check_run(h, h.run_once(11), {'duration': 0.1, 'rate': 100.0}, 11)


BAD_POSITIONS = [
    ('start', (float('nan'), 0.0, 0.0), None, 'start: position must be finite: (nan, 0, 0)'),
    ('goal', (0.0, float('-inf'), 0.0), None, 'goal: position must be finite: (0, -inf, 0)'),
    ('goal', (1e308, 0.0, 0.0), (-1e308, 0.0, 0.0), 'goal: position must be a finite distance '
     'from the start: (1e+308, 0, 0) from (-1e+308, 0, 0)'),
]


def test_plan_refuses_positions_it_cannot_interpolate(harness, capfd):
    h = harness(duration=0.1, rate=100.0)
    for end, position, start, said in BAD_POSITIONS:
        request = parameter_request()
        for pose, given in ((getattr(request, end).pose, position),
                            (request.start.pose, start)):
            if given is not None:
                pose.orientation.w = 1.0
                pose.position.x, pose.position.y, pose.position.z = given
        assert h.call(GetPlan, 'plan', request).plan.poses == []
    time.sleep(0.1)
    err = capfd.readouterr().err
    logged = [line.split(': ', 1)[1] for line in err.splitlines() if '~/plan refused' in line]
    assert logged == ['~/plan refused: ' + said for *_, said in BAD_POSITIONS], err
    assert 'RuntimeWarning' not in err


# -- the parts --------------------------------------------------------------------------

@pytest.mark.parametrize('rate', [1000.0, 30.0, 29.97, 7.0, 1 / 3])
def test_schedule_is_exact_and_due_finds_the_last_sample(rate):
    schedule = Schedule(123_456_789, rate)
    stamps = schedule.stamp(np.arange(2000, dtype=np.int64))
    assert stamps.tolist() == expected_stamps(123_456_789, rate, 2000)
    assert [schedule.stamp(j) for j in (0, 1999)] == [stamps[0], stamps[1999]]
    rng = np.random.default_rng(3)
    for now in rng.integers(stamps[0] - 10**9, stamps[-1], 200).tolist() + stamps[:5].tolist():
        j = schedule.due(now)
        assert j == np.searchsorted(stamps, now, side='right') - 1


def test_serialized_rows_match_ordinary_serialization():
    rng = np.random.default_rng(7)
    columns = rng.normal(size=(5, 7))
    rows = messages.Serialized(PoseStamped, 'some_frame', messages.POSE_FIELDS, columns)
    for i in range(5):
        msg = deserialize_message(rows.stamped(i, 1_700_000_000_123_456_789 + i), PoseStamped)
        assert msg.header.frame_id == 'some_frame'
        assert nanoseconds(msg.header) == 1_700_000_000_123_456_789 + i
        p, o = msg.pose.position, msg.pose.orientation
        assert [p.x, p.y, p.z, o.x, o.y, o.z, o.w] == columns[i].tolist()


def test_serialized_chunks_grow_from_the_first_and_every_row_is_right():
    # A followed plan's first messages are made at once, a few; the chunks after it grow
    # (twice as long each, up to most), tiling the rows in any order they are asked for.
    rng = np.random.default_rng(5)
    count = 3 * 1000 + 77
    columns = rng.normal(size=(count, 7))
    rows = messages.Serialized(PoseStamped, 'f', messages.POSE_FIELDS, columns, chunk=3,
                               most=1000)
    chunks = []
    for i in range(count):
        rows.stamped(i, 0)
        if not chunks or chunks[-1] != rows._chunk[0]:
            chunks.append(rows._chunk[0])
    sizes = np.diff(chunks + [count]).tolist()
    growing = [3 * 2**k for k in range(20) if 3 * 2**k < 1000]
    assert chunks[0] == 0 and sizes[:len(growing)] == growing
    assert all(size == 3 * 2**len(growing) for size in sizes[len(growing):-1])
    assert 0 < sizes[-1] <= 3 * 2**len(growing)
    for i in rng.permutation(count)[:300].tolist() + [0, count - 1, 2, 3, 8, 9]:
        msg = deserialize_message(rows.stamped(i, 10**9 + i), PoseStamped)
        p, o = msg.pose.position, msg.pose.orientation
        assert [p.x, p.y, p.z, o.x, o.y, o.z, o.w] == columns[i].tolist()
        assert nanoseconds(msg.header) == 10**9 + i


def _padding(data, string_at, align=8):
    """Return where the alignment bytes after the CDR string at `string_at` begin and end."""
    end = string_at + 4 + int.from_bytes(data[string_at:string_at + 4], 'little')
    return end, 4 + -(-(end - 4) // align) * align


@pytest.mark.parametrize('frame_id', ['', 'a', 'ab', 'abc', 'map', 'world', 'base_link',
                                      'x' * 7, 'x' * 8, 'x' * 12, 'wörld'])
def test_messages_carry_zeros_in_their_alignment_bytes_and_serialize_message_s_values(
        frame_id):
    # rclpy leaves the bytes that align the body after header.frame_id as its buffer
    # held them; every message made from a template would carry them.
    rng = np.random.default_rng(len(frame_id))
    for msg_type, fields, width in ((PoseStamped, messages.POSE_FIELDS, 7),
                                    (QuaternionStamped, messages.ORIENTATION_FIELDS, 4),
                                    (TwistStamped, messages.TWIST_FIELDS, 3)):
        columns = rng.normal(size=(3, width))
        rows = messages.Serialized(msg_type, frame_id, fields, columns)
        for i in range(3):
            ours = rows.stamped(i, 1_700_000_000_123_456_789 + i)
            theirs = serialize_message(deserialize_message(ours, msg_type))
            end, boundary = _padding(ours, 12)
            assert ours[end:boundary] == bytes(boundary - end)
            assert ours[:end] == theirs[:end] and ours[boundary:] == theirs[boundary:]
    quats = Rotation.random(4, random_state=rng).as_quat()
    path = messages.SerializedPath(frame_id, rng.normal(size=(4, 3)), quats).stamped(
        10**9, 10**9 + np.arange(4))
    got = deserialize_message(path, Path)
    np.testing.assert_array_equal([[p.pose.orientation.x, p.pose.orientation.y,
                                    p.pose.orientation.z, p.pose.orientation.w]
                                   for p in got.poses], quats)
    theirs = serialize_message(got)
    differ = np.flatnonzero(np.frombuffer(path, np.uint8) != np.frombuffer(theirs, np.uint8))
    # Only alignment bytes may differ (rclpy's, not ours): after each frame_id string.
    end, count_at = _padding(path, 12, align=4)  # the path's frame_id, then its pose count
    assert end == 12 + 4 + len(frame_id.encode()) + 1
    padding = set(range(end, count_at))
    # The poses follow their count, each its frame_id after its stamp.
    pose = count_at + 4
    for _ in range(4):
        pose_end, boundary = _padding(path, pose + 8)
        padding |= set(range(pose_end, boundary))
        assert path[pose_end:boundary] == bytes(boundary - pose_end)
        pose = boundary + 7 * 8
    assert set(differ.tolist()) <= padding


def _heap_junk():
    # Freed buffers of nonzero bytes, which the next serialization's buffer may reuse.
    junk = [bytes([0xA5]) * n for n in range(1, 3000, 7)]
    del junk


def test_every_template_is_the_same_bytes_whatever_the_heap_held():
    # The markers of a run (a MarkerArray: strings, sequences of points and colors, an
    # empty image and mesh) and a sphere view: made twice, with the heap's bytes changed
    # in between, the same bytes, which read back as the message they were made of; they
    # differ from serialize_message's only where ours are zero (its alignment bytes).
    quats = Rotation.random(40, random_state=3).as_quat()
    sentinel = messages.Restamped.sentinel
    made = []
    for _ in range(2):
        _heap_junk()
        msg = messages.markers('odom', sentinel(0), quats)
        ours = messages.Restamped(msg, 1).stamped([sentinel(0)])
        # (Its float32 colours read back rounded: compared with rclpy's own bytes read back.)
        assert deserialize_message(ours, MarkerArray) == deserialize_message(
            serialize_message(msg), MarkerArray)
        _heap_junk()
        view = messages.SphereView('odom', 40).stamped(quats, 10**9)
        made.append((ours, view, serialize_message(msg)))
    assert made[0][:2] == made[1][:2]
    for ours, theirs in ((made[0][0], made[0][2]),
                         (made[0][1], serialize_message(deserialize_message(made[0][1],
                                                                            MarkerArray)))):
        assert len(ours) == len(theirs)
        mine, rclpy_s = np.frombuffer(ours, np.uint8), np.frombuffer(theirs, np.uint8)
        assert (mine[mine != rclpy_s] == 0).all()


def test_alignment_bytes_of_empty_structs_and_sequences_are_found_too():
    # A struct of no members is a byte; rmw sizes an empty float64[] with 4 bytes more.
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger
    event = Trigger.Event(request=[Trigger.Request()], response=[])
    data = bytearray(serialize_message(event))
    data[49:52] = b'\xa5' * 3  # the padding after the empty request: heap bytes
    ours = messages._zeroed_alignment(event, bytes(data))
    mine, given = np.frombuffer(ours, np.uint8), np.frombuffer(bytes(data), np.uint8)
    assert ours[49:52] == bytes(3) and (mine[mine != given] == 0).all()
    assert deserialize_message(ours, Trigger.Event) == event
    for state in (JointState(), JointState(name=['a', 'bb'], position=[1.0, 2.0])):
        data = bytearray(serialize_message(state))
        at = len(data) - 8  # the bytes of the end, never written
        data[at:] = b'\xa5' * 8
        ours = messages._zeroed_alignment(state, bytes(data))
        assert ours[at:] == bytes(8)
        assert deserialize_message(ours, JointState) == deserialize_message(bytes(data),
                                                                            JointState)


def test_restamped_path_matches_a_path_built_with_its_stamps():
    rng = np.random.default_rng(11)
    quats = Rotation.random(50, random_state=rng).as_quat()
    positions = rng.normal(size=(50, 3))
    stamps = 5 * 10**18 // 10 + np.arange(50, dtype=np.int64) * 3_333_333
    placeholder = messages.Restamped.sentinel
    built = messages.Restamped(messages.path('map', placeholder(0), placeholder(np.arange(50)),
                                             positions, quats), 50)
    got = deserialize_message(built.stamped(stamps), Path)
    assert nanoseconds(got.header) == stamps[0] and got.header.frame_id == 'map'
    assert [nanoseconds(p.header) for p in got.poses] == stamps.tolist()
    np.testing.assert_array_equal([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                                   for p in got.poses], positions)
    np.testing.assert_array_equal([[p.pose.orientation.x, p.pose.orientation.y,
                                    p.pose.orientation.z, p.pose.orientation.w]
                                   for p in got.poses], quats)
