"""Each private rclpy/rosidl hook of orient_traj.ros.compat exists and behaves as relied on."""
import threading
import time

from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
from nav_msgs.srv import GetPlan
from orient_traj.ros import compat
from orient_traj.ros.spinning import Spinner
import pytest
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from std_msgs.msg import Header


@pytest.fixture
def context():
    context = Context()
    context.init(args=[])
    yield context
    context.try_shutdown()


def test_rcl_errors_are_the_ones_rclpy_init_raises(tmp_path):
    """Unknown --ros-args raise UnknownROSArgsError; another rcl failure RCLError."""
    with pytest.raises(compat.UnknownROSArgsError):
        Context().init(args=['node', '--ros-args', '--no-such-flag'])
    with pytest.raises(compat.RCLError):
        Context().init(args=['node', '--ros-args', '--params-file', str(tmp_path / 'none')])


def test_parameter_overrides_holds_every_launch_value_undeclared(context):
    """Constructor and -p overrides, by name, as Parameters, before any declaration."""
    node = rclpy.create_node('compat_overrides', context=context,
                             parameter_overrides=[Parameter('rate', value=50)],
                             cli_args=['--ros-args', '-p', 'goal:=x', '-p', 'spead:=5.0'])
    try:
        overrides = compat.parameter_overrides(node)
        assert {name: p.value for name, p in overrides.items()
                if name != 'use_sim_time'} == {'rate': 50, 'goal': 'x', 'spead': 5.0}
        assert all(isinstance(p, Parameter) for p in overrides.values())
        assert not node.has_parameter('rate') and not node.has_parameter('spead')
    finally:
        node.destroy_node()


def test_wait_for_callbacks_waits_for_a_callback_running_after_spinning(context):
    """A MultiThreadedExecutor's callback still running in its pool is waited for."""
    node = rclpy.create_node('compat_callbacks', context=context)
    executor = MultiThreadedExecutor(num_threads=2, context=context)
    executor.add_node(node)
    started, release = threading.Event(), threading.Event()

    def slow():
        started.set()
        release.wait(10)

    timer = node.create_timer(0.01, slow)
    try:
        while not started.is_set():
            executor.spin_once(timeout_sec=0.1)
        timer.cancel()
        assert compat.wait_for_callbacks(executor, 0.2) is False
        release.set()
        assert compat.wait_for_callbacks(executor, 5.0) is True
    finally:
        release.set()
        executor.shutdown()
        node.destroy_node()


class Counted(compat.SetsThroughAtomically, Node):
    """A node whose set_parameters_atomically counts its calls and refuses 'refused'."""

    def __init__(self, context):
        self.calls = []
        super().__init__('compat_gate', context=context)
        self.declare_parameter('x', 1.0)

    def set_parameters_atomically(self, parameter_list):
        self.calls.append([p.name for p in parameter_list])
        if any(p.value == -1.0 for p in parameter_list):
            return SetParametersResult(successful=False, reason='refused here')
        return super().set_parameters_atomically(parameter_list)


def call(client_node, srv_type, name, request):
    client = client_node.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=10)
    future = client.call_async(request)
    deadline = time.monotonic() + 10
    while not future.done():
        assert time.monotonic() < deadline
        time.sleep(0.01)
    return future.result()


def test_every_set_passes_set_parameters_atomically(context):
    """set_parameters and both parameter services go through the public override."""
    node = Counted(context)
    client_node = rclpy.create_node('compat_client', context=context)
    executors = [SingleThreadedExecutor(context=context) for _ in range(2)]
    executors[0].add_node(node)
    executors[1].add_node(client_node)
    spinners = [Spinner(executor) for executor in executors]
    try:
        results = node.set_parameters([Parameter('x', value=2.0), Parameter('x', value=-1.0)])
        assert [r.successful for r in results] == [True, False]
        assert node.calls == [['x'], ['x']] and node.get_parameter('x').value == 2.0
        request = SetParameters.Request(parameters=[
            Parameter('x', value=3.0).to_parameter_msg(),
            Parameter('x', value=-1.0).to_parameter_msg()])
        answer = call(client_node, SetParameters, '/compat_gate/set_parameters', request)
        assert [(r.successful, r.reason) for r in answer.results] == [
            (True, ''), (False, 'refused here')]
        atomic = SetParametersAtomically.Request(parameters=[
            Parameter('x', value=4.0).to_parameter_msg()])
        answer = call(client_node, SetParametersAtomically,
                      '/compat_gate/set_parameters_atomically', atomic)
        assert answer.result.successful
        assert node.calls == [['x']] * 5 and node.get_parameter('x').value == 4.0
    finally:
        for spinner in spinners:
            spinner.stop()
        client_node.destroy_node()
        node.destroy_node()


def test_messages_made_without_init_equal_the_constructed_ones():
    """Messages made by point and pose_stamped: equal, readable, serialized alike."""
    made = compat.pose_stamped(7, 8, 'odom', 1.0, 2.0, 3.0, 0.0, 0.0, 0.6, 0.8)
    built = PoseStamped(header=Header(frame_id='odom'), pose=Pose(
        position=Point(x=1.0, y=2.0, z=3.0), orientation=Quaternion(z=0.6, w=0.8)))
    built.header.stamp.sec, built.header.stamp.nanosec = 7, 8
    assert made == built and made.pose.orientation.w == 0.8 and made.header.stamp.nanosec == 8
    assert serialize_message(made) == serialize_message(built)
    assert compat.point(1.0, 2.0, 3.0) == Point(x=1.0, y=2.0, z=3.0)


def test_is_generated_message_tells_rosidl_classes_from_lookalikes():
    """Only the class rosidl made for pkg/msg/Name passes; a same-named class or a service not."""
    assert '_TYPE_SUPPORT' in vars(type(Point))
    assert compat.is_generated_message(Point, 'geometry_msgs', 'Point')
    assert not compat.is_generated_message(Point, 'std_msgs', 'Point')
    assert not compat.is_generated_message(GetPlan, 'nav_msgs', 'GetPlan')

    class Metaclass_Point(type):  # noqa: N801 - the lookalike's point
        _TYPE_SUPPORT = None

    lookalike = Metaclass_Point('Point', (), {'get_fields_and_field_types': lambda: {}})
    assert not compat.is_generated_message(lookalike, 'geometry_msgs', 'Point')
    assert not compat.is_generated_message(None, 'geometry_msgs', 'Point')
