"""The node as a user starts it: a subprocess driven through topics and services."""
import functools
import os
import pathlib
import signal
import subprocess
import time
import warnings

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from scipy.spatial.transform import Rotation
from std_srvs.srv import Trigger
from support import call_service, NODE, spun_client, wait as support_wait, waiting_in
import yaml

CONFIG = pathlib.Path(__file__).resolve().parents[2] / 'config' / 'default.yaml'
DEEP = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE)
# The node's line when it exits without the end of its teardown (ending.Deadline).
TEARDOWN_CUT = 'the process had not ended'
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture(scope='module')
def client():
    with spun_client('test_process_client') as node:
        yield node


wait = functools.partial(support_wait, timeout=20.0, poll=0.02)


def call(client, srv_type, name, request, tries=1):
    """Call a service of the node; `tries` > 1 only where asking twice changes nothing."""
    return call_service(client, srv_type, f'/orient_traj/{name}', request, tries=tries)


def launch(*ros_args):
    return subprocess.Popen([NODE, '--ros-args', *ros_args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=os.environ.copy())


def interrupt(process):
    """SIGINT the node; it must exit 0 within 2 s. Return its log."""
    began = time.monotonic()
    process.send_signal(signal.SIGINT)
    try:
        status = process.wait(timeout=5)
    except subprocess.TimeoutExpired:
        # Where it waits, for the message (a node that does not end is a failure all the
        # same).
        where = '\n'.join(waiting_in(process.pid))
        process.kill()
        log = process.stderr.read() + process.stdout.read()
        pytest.fail(f'the node had not ended 5 s after SIGINT; it waited in:\n{where}\n'
                    f'its log:\n{log[-4000:]}')
    finally:
        if process.poll() is None:
            process.kill()
    elapsed = time.monotonic() - began
    log = process.stderr.read() + process.stdout.read()
    if TEARDOWN_CUT in log:
        # The node kept its promise (its run ended, exit 0 in time); the middleware did not
        # end: where it waited, for whoever looks into Fast DDS's teardown next.
        warnings.warn('the node exited before its teardown had ended:\n'
                      f'{log[log.index(TEARDOWN_CUT):][:6000]}')
    assert status == 0, log
    assert elapsed < 2.0, f'exit took {elapsed:.2f} s'
    assert 'Traceback' not in log, log
    return log


class Poses:
    """Every ~/pose the node sends, kept raw."""

    def __init__(self, client):
        self.raw = []
        self.subscription = client.create_subscription(
            PoseStamped, '/orient_traj/pose', self.raw.append, DEEP, raw=True)

    def take(self, count):
        wait(lambda: len(self.raw) >= count, f'{count} poses')
        time.sleep(0.1)
        got = [deserialize_message(d, PoseStamped) for d in self.raw]
        self.raw.clear()
        return got


def quaternion(pose):
    o = pose.pose.orientation
    return np.array([o.x, o.y, o.z, o.w])


def same_rotation(q, r):
    return abs(abs(float(np.dot(q, r))) - 1.0) < 1e-9


def get_parameters(client, names):
    # The first request to a new process can be lost (ready as soon as the request is matched,
    # not yet the answer), and asking again changes nothing.
    answer = call(client, GetParameters, 'get_parameters', GetParameters.Request(names=names),
                  tries=4)
    return dict(zip(names, (parameter_value_to_python(v) for v in answer.values)))


def set_parameters(client, **values):
    request = SetParameters.Request(parameters=[
        Parameter(name, value=value).to_parameter_msg() for name, value in values.items()])
    return call(client, SetParameters, 'set_parameters', request).results


def stamps_ns(poses):
    return np.array([p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in poses])


def test_command_line_parameters_topics_services_and_sigint(client):
    process = launch('-p', 'duration:=0.5', '-p', 'rate:=100.0', '-p',
                     'goal:=rpy_deg(0, 0, 90)', '-p', 'frame_id:=odom')
    try:
        poses = Poses(client)
        values = get_parameters(client, ['duration', 'rate', 'goal', 'frame_id', 'waypoints'])
        assert values == {'duration': 0.5, 'rate': 100.0, 'goal': 'rpy_deg(0, 0, 90)',
                          'frame_id': 'odom', 'waypoints': []}
        wait(lambda: poses.subscription.get_publisher_count() > 0, 'discovery')
        assert call(client, Trigger, 'start', Trigger.Request()).success
        run = poses.take(51)
        assert len(run) == 51
        assert set(np.diff(stamps_ns(run))) == {10**7}
        assert {p.header.frame_id for p in run} == {'odom'}
        assert same_rotation(quaternion(run[0]), [0.0, 0.0, 0.0, 1.0])
        assert same_rotation(quaternion(run[-1]), [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)])
        paths = []
        client.create_subscription(Path, '/orient_traj/path', paths.append, LATCHED)
        wait(lambda: paths, 'the latched path')
        assert len(paths[0].poses) == 51

        # Bad values at run time: refused with the reason, the previous run unchanged.
        for name, value, reason in (('goal', 'euler_XXZ(0, 0, 1)', 'goal'),
                                    ('rate', -1.0, 'rate'),
                                    ('method', 'cubic', 'method')):
            result, = set_parameters(client, **{name: value})
            assert not result.successful and reason in result.reason, result.reason
        assert get_parameters(client, ['goal'])['goal'] == 'rpy_deg(0, 0, 90)'
        assert call(client, Trigger, 'start', Trigger.Request()).success
        assert len(poses.take(51)) == 51

        # A good change takes effect at the next start.
        assert all(r.successful for r in set_parameters(
            client, goal='axis_angle(1, 0, 0, pi/2)', duration=0.2))
        assert call(client, Trigger, 'start', Trigger.Request()).success
        run = poses.take(21)
        assert len(run) == 21
        assert same_rotation(quaternion(run[-1]), [np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])

        request = GetPlan.Request()
        request.start.pose.orientation.w = request.goal.pose.orientation.w = 0.0
        plan = call(client, GetPlan, 'plan', request).plan
        assert len(plan.poses) == 21 and plan.header.frame_id == 'odom'
        request.goal.pose.orientation.w = 3.0
        assert call(client, GetPlan, 'plan', request).plan.poses == []
    finally:
        log = interrupt(process)
    assert 'run 1 completed: 51 samples published, span 0.500000 s' in log
    assert 'run 3 completed: 21 samples published, span 0.200000 s' in log
    assert '~/plan refused: goal' in log


def test_params_file_loads_the_paper_scenario(client):
    with open(CONFIG) as config:
        expected = yaml.safe_load(config)['orient_traj']['ros__parameters']
    process = launch('--params-file', str(CONFIG))
    try:
        poses = Poses(client)
        values = get_parameters(client, list(expected))
        assert values == expected
        assert values['goal'] == 'euler_WUW(0, 2.3562, -pi/2)'
        assert all(r.successful for r in set_parameters(client, duration=0.2))
        wait(lambda: poses.subscription.get_publisher_count() > 0, 'discovery')
        assert call(client, Trigger, 'start', Trigger.Request()).success
        run = poses.take(21)
        assert len(run) == 21
        goal = Rotation.from_euler('ZXZ', [0.0, 2.3562, -np.pi / 2]).as_quat()
        assert same_rotation(quaternion(run[-1]), goal)
    finally:
        interrupt(process)


def test_a_section_for_every_node_may_hold_other_nodes_parameters(client, tmp_path):
    params_file = tmp_path / 'params.yaml'
    params_file.write_text('/**:\n  ros__parameters:\n    robot_radius: 0.3\n'
                           'orient_traj:\n  ros__parameters:\n    rate: 50.0\n')
    process = launch('--params-file', str(params_file))
    try:
        assert get_parameters(client, ['rate']) == {'rate': 50.0}
    finally:
        log = interrupt(process)
    assert 'ignored (from a section for every node): robot_radius: is not a parameter' in log


def test_sigint_while_streaming_exits_cleanly(client):
    process = launch('-p', 'autostart:=true', '-p', 'mode:=pingpong', '-p', 'rate:=500.0',
                     '-p', 'duration:=0.5')
    try:
        poses = Poses(client)
        assert len(poses.take(200)) >= 200
    finally:
        log = interrupt(process)
    assert 'run 1 shut down' in log


@pytest.mark.parametrize('ros_args, named', [
    (['-p', 'goal:=foo(1)'], 'goal'),
    (['-p', 'rate:=abc'], 'rate'),
    (['-p', 'duration:=-1.0'], 'duration'),
    (['-p', 'mode:=forever'], 'mode'),
    (['-p', 'waypoints:=["rpy(0, 0, 1)", "axis_angle(0, 0, 0, 1)"]'], 'waypoints[1]'),
    (['--params-file', '/nonexistent/orient_traj.yaml'], 'params file'),
    (['-p', 'spead:=5.0'], 'spead: is not a parameter of orient_traj'),
    (['-p', 'goal:='], "goal: must have a value: ''"),
])
def test_a_bad_launch_is_one_error_line_and_exit_2(ros_args, named):
    process = launch(*ros_args)
    out, err = process.communicate(timeout=20)
    assert process.returncode == 2, err
    assert 'Traceback' not in err + out
    lines = [line for line in err.splitlines() if named in line]
    assert len(lines) == 1, err
