"""The node's motion parameters: max_jerk, and duration 0 as the least time the limits allow."""
import math
import re
import time

from geometry_msgs.msg import PoseStamped
from nav_msgs.srv import GetPlan
import numpy as np
from orient_traj.ros import parameters
from orient_traj.ros.node import OrientTrajNode
from orient_traj.ros.parameters import StartupError
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from scipy.spatial.transform import Rotation
from std_srvs.srv import Trigger
from support import (
    InProcess, parameter_request, rclpy_session, ruckig_motion, wait as support_wait)

NAMESPACE = '/motion_params'
ANGLE = 2.3
RATE = 100.0
LIMITS = {'max_velocity': 3.0, 'max_acceleration': 10.0, 'max_jerk': 50.0}
LAUNCH = {'start': 'quaternion(0, 0, 0, 1)', 'goal': f'axis_angle(0, 0, 1, {ANGLE})',
          'profile': 'scurve', 'duration': 0.0, 'rate': RATE, **LIMITS}
# The goal, independently: a turn of ANGLE about z.
GOAL_Q = Rotation.from_rotvec([0.0, 0.0, ANGLE]).as_quat()
NO_LIMIT = 'duration: 0 (least time) needs max_velocity, max_acceleration or max_jerk set'
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)

wait = support_wait


def least_samples():
    """Return the samples of the least-time run: ruckig's 1-D optimum over ANGLE, gridded."""
    traj = ruckig_motion(ANGLE, LIMITS['max_velocity'], LIMITS['max_acceleration'],
                         LIMITS['max_jerk'])
    steps = traj.duration * RATE
    assert abs(steps - round(steps)) > 1e-6, 'the case must not sit on a grid point'
    return math.ceil(steps) + 1


class Running(InProcess):
    """The node launched with duration 0 and the limits, and a client on its pose topic."""

    def __init__(self):
        node = OrientTrajNode(namespace=NAMESPACE, parameter_overrides=[
            Parameter(name, value=value) for name, value in LAUNCH.items()])
        super().__init__(node, 'motion_params_client', PoseStamped,
                         f'{NAMESPACE}/orient_traj/pose', DEEP, NAMESPACE)

    def set_atomically(self, **values):
        return self.node.set_parameters_atomically(
            [Parameter(name, value=value) for name, value in values.items()])

    def run_once(self, samples):
        """Start a run; return its poses once `samples` arrived and no more follow."""
        with self.lock:
            self.raw.clear()
        answer = self.call(Trigger, 'start', Trigger.Request())
        assert answer.success, answer.message
        wait(lambda: len(self.raw) >= samples, 'the run')
        # A run longer than `samples` would go on: wait until nothing more arrives.
        count = -1
        while count != len(self.raw):
            count = len(self.raw)
            time.sleep(0.3)
        with self.lock:
            return [deserialize_message(d, PoseStamped) for d in self.raw]


@pytest.fixture(scope='module')
def running():
    with rclpy_session(Running) as harness:
        yield harness


def nanoseconds(header):
    return header.stamp.sec * 10 ** 9 + header.stamp.nanosec


def quaternion(pose):
    q = pose.orientation
    return np.array([q.x, q.y, q.z, q.w])


def test_the_limits_are_declared_as_bounds_on_norms_max_jerk_among_them(running):
    """max_jerk is declared like max_velocity: a double from 0 (unset) to MAX_LIMIT."""
    names = ('max_velocity', 'max_acceleration', 'max_jerk', 'duration')
    described = dict(zip(names, running.node.describe_parameters(list(names))))
    for name, what in (('max_velocity', 'angular velocity'),
                       ('max_acceleration', 'angular acceleration'),
                       ('max_jerk', 'angular jerk')):
        d = described[name]
        assert d.type == ParameterType.PARAMETER_DOUBLE, name
        (span,) = d.floating_point_range
        assert (span.from_value, span.to_value) == (0.0, parameters.MAX_LIMIT), name
        assert f'norm of the {what}' in d.description, d.description
        assert 'every method and profile' in d.description, d.description
        assert 'trapezoidal' not in d.description, d.description
        assert parameters.default(name).value == 0.0
        assert running.node.get_parameter(name).value == LIMITS[name]
    # 0 is least time now: within the range the descriptor offers.
    assert described['duration'].floating_point_range[0].from_value == 0.0
    assert 'least time' in described['duration'].description


def test_duration_zero_streams_and_plans_the_least_time(running):
    """With duration 0 a run and a ~/plan answer last ruckig's optimum, on the rate grid."""
    samples = least_samples()
    poses = running.run_once(samples)
    assert len(poses) == samples
    stamps = np.array([nanoseconds(p.header) for p in poses])
    assert np.all(np.diff(stamps) == round(1e9 / RATE))
    assert abs(abs(quaternion(poses[0].pose) @ [0, 0, 0, 1]) - 1) < 1e-9
    assert abs(abs(quaternion(poses[-1].pose) @ GOAL_Q) - 1) < 1e-9
    path = running.call(GetPlan, 'plan', parameter_request()).plan
    assert len(path.poses) == samples
    assert nanoseconds(path.poses[-1].header) - nanoseconds(path.poses[0].header) == round(
        (samples - 1) * 1e9 / RATE)
    assert running.node.get_parameter('duration').value == 0.0


def test_duration_zero_without_a_limit_is_refused_and_the_values_kept(running):
    """Least time needs a limit: a set leaving none is refused in one line, atomically."""
    before = running.node.values()
    for changes in (dict.fromkeys(LIMITS, 0.0),
                    {'duration': 0.0, 'max_velocity': 0.0, 'max_acceleration': 0.0,
                     'max_jerk': 0.0, 'rate': 50.0}):
        result = running.set_atomically(**changes)
        assert not result.successful, changes
        assert result.reason.startswith(NO_LIMIT + ': '), result.reason
        assert '\n' not in result.reason
        assert running.node.values() == before
    # One limit left is enough, and a duration with no limit is the usual plan.
    for changes in ({'max_velocity': 0.0, 'max_acceleration': 0.0},
                    {'duration': 1.0, 'max_velocity': 0.0, 'max_acceleration': 0.0,
                     'max_jerk': 0.0}):
        try:
            result = running.set_atomically(**changes)
            assert result.successful, (changes, result.reason)
        finally:
            assert running.set_atomically(**{**LIMITS, 'duration': 0.0}).successful
    assert running.node.values() == before


def test_duration_zero_without_a_limit_is_refused_at_launch():
    """At launch the same rule is the one line the node exits with."""
    with pytest.raises(StartupError) as refused:
        OrientTrajNode(namespace=NAMESPACE + '_launch', parameter_overrides=[
            Parameter('duration', value=0.0), Parameter('rate', value=RATE)])
    assert str(refused.value).startswith('invalid parameters: ' + NO_LIMIT), str(refused.value)


def numbers(text):
    return [float(x) for x in re.findall(r'\d+(?:\.\d+)?(?:e[+-]?\d+)?', text)]


def test_a_max_jerk_the_plan_breaks_is_refused_with_the_peak(running):
    """A quintic over 2.3 rad in 0.5 s peaks at |j| = 60·θ/T³ = 1104 rad/s³, at t = 0."""
    peak = 60 * ANGLE / 0.5 ** 3
    before = running.node.values()
    unlimited = {'profile': 'quintic', 'duration': 0.5, 'max_velocity': 0.0,
                 'max_acceleration': 0.0}
    for limit in (1.0, peak * 0.996):
        result = running.set_atomically(**unlimited, max_jerk=limit)
        assert not result.successful, limit
        assert result.reason.startswith('max_jerk: '), result.reason
        assert '\n' not in result.reason
        assert any(abs(x - peak) < 1e-3 * peak for x in numbers(result.reason)), result.reason
        assert running.node.values() == before
    try:
        result = running.set_atomically(**unlimited, max_jerk=peak * 1.004)
        assert result.successful, result.reason
    finally:
        kept = {name: before[name] for name in ('profile', 'duration', *LIMITS)}
        assert running.set_atomically(**kept).successful
    assert running.node.values() == before
