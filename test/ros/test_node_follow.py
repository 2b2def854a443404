"""Following goals (README, The ROS 2 node): the node as a user starts it, given goals."""
import functools
import os
import re
import signal
import subprocess
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
import numpy as np
from orient_traj.bag.reader import BagReader
from orient_traj.ros.follow import PATH_PERIOD_S
from orient_traj.text import parse_spec
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from scipy.spatial.transform import Rotation
from std_srvs.srv import Trigger
from support import call_service, NODE, run_cli_batch, spun_client, wait as support_wait

DEEP = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE)
V_MAX, A_MAX, J_MAX = 2.0, 6.0, 40.0
RATE = 500.0
# Whole nanoseconds per sample at every rate used here: the grid is exact in integers.
PERIOD_NS = {500.0: 2_000_000, 250.0: 4_000_000}
LAUNCH = {'method': 'slerp', 'profile': 'scurve', 'duration': '0.0', 'rate': f'{RATE}',
          'max_velocity': f'{V_MAX}', 'max_acceleration': f'{A_MAX}', 'max_jerk': f'{J_MAX}',
          'start': 'rpy_deg(0, 0, 0)', 'goal': 'rpy_deg(0, 0, 170)', 'frame_id': 'world'}
# About 1.8 s at the limits: long enough for a goal to arrive mid-run.
FAR = 'rpy_deg(0, 0, 170)'
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
# The samples the stream is let run before a goal is sent (about 0.5 s at RATE).
MID_RUN = 250
wait = functools.partial(support_wait, timeout=20.0, poll=0.01)


def unit(axis, angle):
    return Rotation.from_rotvec(np.asarray(axis, dtype=float) / np.linalg.norm(axis)
                                * angle).as_quat()


def same_rotation(q, r, tol=1e-9):
    return abs(abs(float(np.dot(q, r))) - 1.0) < tol


class Process:
    """The node as a subprocess, its log read as it comes, and a client's view of it."""

    def __init__(self, client):
        args = [NODE, '--ros-args']
        for name, value in LAUNCH.items():
            args += ['-p', f'{name}:={value}']
        env = dict(os.environ, RCUTILS_LOGGING_BUFFERED_STREAM='0')
        self.process = subprocess.Popen(args, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True, env=env)
        self.lines = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.client = client
        self.poses, self.twists, self.diagnostics, self.paths = [], [], [], []
        client.create_subscription(PoseStamped, '/orient_traj/pose',
                                   lambda m: self.poses.append(m), DEEP, raw=True)
        client.create_subscription(TwistStamped, '/orient_traj/twist',
                                   lambda m: self.twists.append(m), DEEP, raw=True)
        client.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics.append,
                                   DEEP)
        # Every ~/path as it comes (its time of arrival, its bytes): volatile, so only those
        # published from now on.
        client.create_subscription(Path, '/orient_traj/path',
                                   lambda m: self.paths.append((time.monotonic(), m)), DEEP,
                                   raw=True)
        self.goals = client.create_publisher(PoseStamped, '/orient_traj/goal', 10)
        wait(lambda: self.goals.get_subscription_count() > 0, 'the ~/goal subscription')
        self.values(['goal'])

    def _read(self):
        for line in self.process.stdout:
            self.lines.append(line.rstrip('\n'))

    def call(self, srv_type, name, request, tries=1):
        return call_service(self.client, srv_type, f'/orient_traj/{name}', request, tries=tries)

    def values(self, names):
        # The first request to a new process can be lost; asking again changes nothing.
        answer = self.call(GetParameters, 'get_parameters', GetParameters.Request(names=names),
                           tries=4)
        return dict(zip(names, (parameter_value_to_python(v) for v in answer.values)))

    def configure(self, **values):
        request = SetParameters.Request(parameters=[
            Parameter(name, value=value).to_parameter_msg() for name, value in values.items()])
        results = self.call(SetParameters, 'set_parameters', request).results
        assert all(r.successful for r in results), [r.reason for r in results]

    def start(self):
        return self.call(Trigger, 'start', Trigger.Request())

    def goal(self, q, frame_id=''):
        msg = PoseStamped()
        msg.header.frame_id = frame_id
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in q)
        self.goals.publish(msg)

    def mark(self):
        """Forget what was received so far; return where the log is now."""
        self.poses.clear()
        self.twists.clear()
        return len(self.lines)

    def line(self, pattern, since=0, timeout=20.0):
        """Wait for a log line after `since` that matches `pattern`; return its match."""
        found = []

        def seen():
            found[:] = [m for m in (re.search(pattern, line) for line in self.lines[since:])
                        if m]
            return found

        wait(seen, f'a log line {pattern!r}', timeout=timeout)
        return found[0]

    def said(self, pattern, since=0):
        return [line for line in self.lines[since:] if re.search(pattern, line)]

    def run_number(self, since):
        return int(self.line(r'run (\d+) started', since).group(1))

    def completed(self, since):
        number = self.run_number(since)
        self.line(rf'run {number} completed', since)
        return number

    def run_to_end(self):
        """Start a run with the parameters set, wait until it completes; return its stream."""
        since = self.mark()
        assert self.start().success
        self.completed(since)
        return self.stream()

    def stream(self, count=None):
        """Return the samples received so far: stamps (ns), q (N, 4), ω (N, 3)."""
        if count is not None:
            wait(lambda: len(self.poses) >= count and len(self.twists) >= count,
                 f'{count} samples')
        else:
            # Every sample published is on its way: let the last ones arrive.
            time.sleep(0.2)
        size = min(len(self.poses), len(self.twists)) if count is None else count
        poses = [deserialize_message(d, PoseStamped) for d in self.poses[:size]]
        twists = [deserialize_message(d, TwistStamped) for d in self.twists[:size]]
        assert len(poses) == len(twists)
        stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                           for m in poses], dtype=np.int64)
        twist_stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                                 for m in twists], dtype=np.int64)
        np.testing.assert_array_equal(stamps, twist_stamps)
        q = np.array([[p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                       p.pose.orientation.w] for p in poses])
        w = np.array([[t.twist.angular.x, t.twist.angular.y, t.twist.angular.z]
                      for t in twists])
        return stamps, q, w

    def close(self):
        began = time.monotonic()
        self.process.send_signal(signal.SIGINT)
        try:
            status = self.process.wait(timeout=5)
        finally:
            if self.process.poll() is None:
                self.process.kill()
        self._reader.join(timeout=5)
        log = '\n'.join(self.lines)
        assert status == 0, log
        assert time.monotonic() - began < 2.0, log
        assert 'Traceback' not in log, log


@pytest.fixture(scope='module')
def node():
    """One node for the module: each test sets what it needs and leaves it idle."""
    with spun_client('test_follow_client') as client:
        process = Process(client)
        try:
            yield process
        finally:
            process.close()


@pytest.fixture()
def fresh(node):
    """Set the launch parameters again, with no run streaming."""
    node.call(Trigger, 'stop', Trigger.Request())
    node.configure(mode='once', rate=RATE, start=LAUNCH['start'], goal=FAR, record_dir='')
    return node


def steps(q):
    """Return the angle of each step between consecutive samples, rad."""
    r = Rotation.from_quat(q)
    return (r[1:] * r[:-1].inv()).magnitude()


def assert_continuous(stamps, q, w, rate=RATE):
    """
    Assert a stream keeps the limits and has no jump, on an exact grid with no gap.

    The bounds are those of the mean value theorem, exact up to rounding: a step turns at
    most h·max|ω| over it, and |ω| grows at most a_max·h/2 from the nearer end to the
    middle; |Δω| <= a_max·h; and the second difference of ω is the jerk weighed by a
    triangle of area h², so the change of α by finite differences is at most j_max·h. A
    shade above 1 allows for the planners' own LIMIT_TOLERANCE and for rounding.
    """
    h = 1 / rate
    np.testing.assert_array_equal(np.diff(stamps), PERIOD_NS[rate])
    speed = np.linalg.norm(w, axis=1)
    assert speed.max() <= V_MAX * (1 + 1e-6)
    ends = np.maximum(speed[1:], speed[:-1])
    assert (steps(q) <= h * (ends + A_MAX * h / 2) * (1 + 1e-6) + 1e-9).all(), \
        np.argmax(steps(q) - h * ends)
    # The quaternions themselves are continuous too (no flip of sign, q to -q).
    assert (np.sum(q[1:] * q[:-1], axis=1) > 0).all()
    assert np.linalg.norm(np.diff(w, axis=0), axis=1).max() <= A_MAX * h * (1 + 1e-3)
    alpha = np.diff(w, axis=0) / h
    assert np.linalg.norm(np.diff(alpha, axis=0), axis=1).max() <= J_MAX * h * (1 + 1e-3)


def assert_ends_at(q, w, goal):
    assert same_rotation(q[-1], goal), (q[-1], goal)
    np.testing.assert_array_equal(w[-1], 0.0)


def goal_parameter(node):
    return parse_spec(node.values(['goal'])['goal'], name='goal').quaternion


def test_a_goal_mid_run_is_followed_from_the_current_state(fresh):
    """The rest of a run goes on from its state to a goal from ~/goal, within every limit."""
    node = fresh
    since = node.mark()
    assert node.start().success
    node.stream(MID_RUN)
    goal = unit([1.0, 1.0, 0.0], 2.0)
    node.goal(goal)
    number = node.completed(since)
    stamps, q, w = node.stream()
    follows = node.said(rf'run {number} follows', since)
    assert len(follows) == 1, node.lines[since:]
    assert same_rotation(q[0], IDENTITY)
    assert_continuous(stamps, q, w)
    assert_ends_at(q, w, goal)
    assert same_rotation(goal_parameter(node), goal)


def test_start_mid_run_follows_the_goal_parameter_without_a_jump(fresh):
    """~/start while streaming goes to the goal parameter from the current state."""
    node = fresh
    since = node.mark()
    assert node.start().success
    node.stream(MID_RUN)
    goal = unit([0.0, 1.0, 1.0], -1.5)
    node.configure(goal='axis_angle(0, 1, 1, -1.5)')
    answer = node.start()
    assert answer.success and 'follows' in answer.message, answer.message
    number = node.completed(since)
    stamps, q, w = node.stream()
    assert node.run_number(since) == number and not node.said(rf'run {number + 1} started',
                                                              since)
    assert same_rotation(q[0], IDENTITY)
    assert_continuous(stamps, q, w)
    assert_ends_at(q, w, goal)


def test_start_current_begins_each_run_where_the_last_ended(fresh):
    """With start: current, a run begins at the last published orientation."""
    node = fresh
    node.configure(start='current', goal='rpy_deg(0, 0, 40)')
    _, first_q, first_w = node.run_to_end()
    for text in ('rpy_deg(30, 0, 0)', 'axis_angle(0, 1, 0, 0.7)'):
        node.configure(goal=text)
        stamps, q, w = node.run_to_end()
        np.testing.assert_array_equal(q[0], first_q[-1])
        np.testing.assert_array_equal(w[0], 0.0)
        assert_continuous(stamps, q, w)
        assert_ends_at(q, w, parse_spec(text).quaternion)
        first_q = q


def test_plan_with_start_current_starts_where_the_last_run_ended(fresh):
    """~/plan's start: current is the last published orientation once a run has ended."""
    node = fresh
    node.configure(start='current', goal='rpy_deg(0, 0, 40)')
    _, q, _ = node.run_to_end()
    # All zeros: the parameters (start: current, the goal); the run ended there.
    request = GetPlan.Request()
    request.start.pose.orientation.w = request.goal.pose.orientation.w = 0.0
    answer = node.call(GetPlan, 'plan', request)
    first = answer.plan.poses[0].pose.orientation
    np.testing.assert_array_equal([first.x, first.y, first.z, first.w], q[-1])
    last = answer.plan.poses[-1].pose.orientation
    assert same_rotation([last.x, last.y, last.z, last.w], q[-1])


def test_an_idle_goal_starts_a_run_from_the_last_orientation(fresh):
    """A goal with no run streaming: a run from the last published orientation at rest."""
    node = fresh
    _, before, _ = node.run_to_end()
    goal = unit([1.0, -2.0, 0.5], 1.2)
    since = node.mark()
    node.goal(goal, frame_id='world')
    number = node.completed(since)
    assert node.said(rf'run {number} started.*to the goal from ~/goal', since)
    stamps, q, w = node.stream()
    np.testing.assert_allclose(q[0], before[-1], atol=1e-12)
    np.testing.assert_array_equal(w[0], 0.0)
    assert_continuous(stamps, q, w)
    assert_ends_at(q, w, goal)
    assert same_rotation(goal_parameter(node), goal)


def test_goals_at_100_hz_keep_the_stream_continuous(fresh):
    """A goal every 10 ms for a second: no jump, the last goal reached at rest."""
    node = fresh
    since = node.mark()
    assert node.start().success
    node.stream(MID_RUN)
    goals = [unit([np.cos(a), np.sin(a), 1.0], 1.0 + 0.5 * np.sin(3 * a))
             for a in np.linspace(0.0, 2.0, 100)]
    began = time.monotonic()
    for k, goal in enumerate(goals):
        time.sleep(max(0.0, began + 0.01 * k - time.monotonic()))
        node.goal(goal)
    number = node.completed(since)
    stamps, q, w = node.stream()
    assert len(node.said(rf'run {number} follows', since)) >= 2
    assert_continuous(stamps, q, w)
    assert_ends_at(q, w, goals[-1])


def test_goals_at_100_hz_give_a_path_a_few_times_a_second_the_last_the_plan_streamed(fresh):
    """~/path at most every PATH_PERIOD_S while goals come; the last is what then streamed."""
    node = fresh
    since = node.mark()
    assert node.start().success
    node.stream(MID_RUN)
    paths = len(node.paths)
    goals = [unit([1.0, np.sin(a), np.cos(a)], 0.8 + 0.4 * np.cos(2 * a))
             for a in np.linspace(0.0, 3.0, 100)]
    began = time.monotonic()
    for k, goal in enumerate(goals):
        time.sleep(max(0.0, began + 0.01 * k - time.monotonic()))
        node.goal(goal)
    sent = time.monotonic()
    number = node.completed(since)
    stamps, q, w = node.stream()
    arrived = node.paths[paths:]
    switches = len(node.said(rf'run {number} follows', since))
    # One at the first switch, then one each period at most until the last plan's (a path
    # at every switch would be dozens, 10 ms apart); half a period of slack for this
    # client's own delays in taking them.
    assert 1 <= len(arrived) <= 3 + (sent - began) / PATH_PERIOD_S, (len(arrived), switches)
    times = [t for t, _ in arrived]
    assert all(b - a >= PATH_PERIOD_S / 2 for a, b in zip(times, times[1:])), np.diff(times)
    last = deserialize_message(arrived[-1][1], Path)
    path_stamps = np.array([p.header.stamp.sec * 10**9 + p.header.stamp.nanosec
                            for p in last.poses], dtype=np.int64)
    path_q = np.array([[p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                        p.pose.orientation.w] for p in last.poses])
    # The plan the run ended with, pose for pose: the stream from where it began.
    first = int(np.searchsorted(stamps, path_stamps[0]))
    np.testing.assert_array_equal(path_stamps, stamps[first:])
    np.testing.assert_allclose(path_q, q[first:], atol=1e-12)
    assert same_rotation(path_q[-1], goals[-1])


@pytest.mark.parametrize('mode', ['pingpong', 'loop'])
def test_loop_and_pingpong_cycle_to_the_new_goal(fresh, mode):
    """A cycling run given a goal keeps cycling, between the start and the new goal."""
    node = fresh
    node.configure(mode=mode, rate=250.0, goal='rpy_deg(0, 0, 90)')
    since = node.mark()
    assert node.start().success
    node.stream(100)
    goal = unit([1.0, 0.0, 0.0], 0.6)
    node.goal(goal)
    number = node.line(r'run (\d+) follows', since).group(1)
    # The splice (about 1.5 s) and two legs of about 0.8 s after it, with a margin.
    time.sleep(4.0)
    node.call(Trigger, 'stop', Trigger.Request())
    node.line(rf'run {number} stopped', since)
    stamps, q, w = node.stream()
    assert not node.said('refused|error|Error', since), node.lines[since:]
    rest = np.flatnonzero(np.linalg.norm(w, axis=1) == 0.0)
    at_goal = [i for i in rest if same_rotation(q[i], goal)]
    at_start = [i for i in rest if same_rotation(q[i], IDENTITY)]
    # At rest only at the ends of the new cycle (not at the first goal, nor held anywhere).
    assert sorted(at_goal + at_start) == list(rest)
    arrivals = [i for i in at_goal if i - 1 not in at_goal]
    assert len(arrivals) >= 2, (len(rest), arrivals)
    if mode == 'pingpong':
        assert_continuous(stamps, q, w, rate=250.0)
        # Back to the start between two arrivals at the goal.
        assert any(arrivals[0] < i < arrivals[1] for i in at_start)
    else:
        # The only jumps: from the goal at rest back to the start, at rest.
        h = 1 / 250.0
        speed = np.linalg.norm(w, axis=1)
        bound = h * (np.maximum(speed[1:], speed[:-1]) + A_MAX * h / 2) * (1 + 1e-6) + 1e-9
        jumps = np.flatnonzero(steps(q) > bound)
        assert len(jumps) >= 2
        for i in jumps:
            assert same_rotation(q[i], goal) and same_rotation(q[i + 1], IDENTITY)
            assert not w[i].any() and not w[i + 1].any()
        np.testing.assert_array_equal(np.diff(stamps), PERIOD_NS[250.0])


def test_a_recorded_run_holds_its_whole_stream_and_each_switch(fresh, tmp_path):
    """The bag of a followed run: every sample on the grid, one retarget record a switch."""
    node = fresh
    node.configure(record_dir=str(tmp_path))
    since = node.mark()
    assert node.start().success
    node.stream(MID_RUN)
    node.goal(unit([0.0, 1.0, 0.0], 1.0))
    node.stream(MID_RUN + 150)
    last = unit([1.0, 0.0, 1.0], -1.0)
    node.goal(last)
    number = node.completed(since)
    node.line(rf'run {number} recorded \d+ messages in', since)
    node.configure(record_dir='')
    stamps, q, w = node.stream()
    assert_continuous(stamps, q, w)
    assert_ends_at(q, w, last)
    switches = len(node.said(rf'run {number} follows', since))
    assert switches == 2, node.lines[since:]
    (bag,) = tmp_path.glob('*/metadata.yaml')
    reader = BagReader(bag.parent)
    recorded = [deserialize_message(m.data, PoseStamped)
                for m in reader.messages(['/orient_traj/pose'])]
    recorded_stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                                for m in recorded], dtype=np.int64)
    np.testing.assert_array_equal(recorded_stamps, stamps)
    # The run's ~/path, then one for each plan followed; the last, that of the plan the run
    # ended with, pose for pose.
    paths = [deserialize_message(m.data, Path) for m in reader.messages(['/orient_traj/path'])]
    assert len(paths) == 1 + switches
    path_stamps = np.array([p.header.stamp.sec * 10**9 + p.header.stamp.nanosec
                            for p in paths[-1].poses], dtype=np.int64)
    first = int(np.searchsorted(stamps, path_stamps[0]))
    np.testing.assert_array_equal(path_stamps, stamps[first:])
    assert same_rotation([paths[-1].poses[-1].pose.orientation.x,
                          paths[-1].poses[-1].pose.orientation.y,
                          paths[-1].poses[-1].pose.orientation.z,
                          paths[-1].poses[-1].pose.orientation.w], last)
    retargets = sorted(name for name in reader.metadata if name.startswith(
        'orient_traj.retarget.'))
    assert len(retargets) == switches, sorted(reader.metadata)
    ((status, out, err),) = run_cli_batch([['info', str(bag.parent)]])
    assert status == 0, err
    assert f'Retargets:         {switches}' in out, out


@pytest.mark.parametrize('q, frame_id, reason', [
    ((0.0, 0.0, 0.0, 0.0), '', 'unit quaternion'),
    ((0.0, float('nan'), 0.0, 1.0), '', 'finite'),
    ((0.0, 0.0, 0.0, 1.5), '', 'unit quaternion'),
    ((0.0, 0.0, 0.0, 1.0), 'other', 'header.frame_id'),
])
def test_a_bad_goal_is_dropped_and_the_run_goes_on(fresh, q, frame_id, reason):
    """A bad ~/goal is one warning; the run goes on to its own goal, untouched."""
    node = fresh
    since = node.mark()
    assert node.start().success
    node.stream(MID_RUN)
    node.goal(q, frame_id)
    number = node.completed(since)
    stamps, quats, w = node.stream()
    dropped = node.said('goal dropped: ~/goal: ', since)
    assert len(dropped) == 1 and reason in dropped[0], node.lines[since:]
    assert not node.said('follows', since)
    assert_continuous(stamps, quats, w)
    assert_ends_at(quats, w, parse_spec(FAR).quaternion)
    assert node.said(rf'run {number} completed: {len(stamps)} samples', since)


KEYS = {'state', 'run', 'rate', 'samples_published', 'late_ticks', 'max_lateness_ms',
        'retargets', 'recording'}


def test_diagnostics_report_the_stream(fresh):
    """/diagnostics: the node's status with every value, its level true to the late ticks."""
    node = fresh
    since = node.mark()
    node.diagnostics.clear()
    assert node.start().success
    node.stream(MID_RUN)
    node.goal(unit([0.0, 0.0, 1.0], -1.0))
    number = node.completed(since)
    stamps, _, _ = node.stream()
    count = len(node.diagnostics)
    wait(lambda: len(node.diagnostics) > count, 'a report after the run', timeout=3.0)
    statuses = [status for array in node.diagnostics for status in array.status]
    assert statuses and {s.name for s in statuses} == {'orient_traj: orient_traj'}
    reports = [(s.level, {kv.key: kv.value for kv in s.values}) for s in statuses]
    for level, values in reports:
        assert KEYS <= set(values), values
        assert level in (DiagnosticStatus.OK, DiagnosticStatus.WARN)
    # WARN exactly for a report that found new late ticks while streaming (no recording).
    for (_, before), (level, values) in zip(reports, reports[1:]):
        if values['run'] != before['run'] or values['state'] != 'streaming':
            continue
        late = int(values['late_ticks']) > int(before['late_ticks'])
        assert (level == DiagnosticStatus.WARN) == late, (before, values)
    level, final = reports[-1]
    assert final['state'] == 'idle' and final['run'] == str(number)
    assert level == DiagnosticStatus.OK
    assert final['samples_published'] == str(len(stamps))
    assert final['retargets'] == '1' and final['recording'] == 'off'
    assert final['rate'] == f'{RATE:g}'
    assert any(values['state'] == 'streaming' for _, values in reports)
