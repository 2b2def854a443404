"""The orient_traj ROS 2 node, wired: its topics, services, clock, runs and ~/plan helper."""
import os
import threading
import time

from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped
from nav_msgs.msg import Path
import numpy as np
import orient_traj as ot
from orient_traj.bag import naming
from orient_traj.bag.recorder import Recorder
from orient_traj.errors import clip
from orient_traj.ros import messages, parameters, realtime
from orient_traj.ros.parameters import StartupError
from orient_traj.ros.plan_server import PlanServer
from orient_traj.ros.streamer import refused, RunError, Streamer
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

NODE_NAME = 'orient_traj'
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# (private topic, type, QoS), in the order a sample publishes them.
TOPICS = (
    ('pose', PoseStamped, STREAM_QOS),
    ('orientation', QuaternionStamped, STREAM_QOS),
    ('twist', TwistStamped, STREAM_QOS),
    ('path', Path, LATCHED_QOS),
    ('markers', MarkerArray, LATCHED_QOS),
)
# Time from ~/start to sample 0, so that the path, the markers and the streaming thread's
# start-up do not make the first samples late.
LEAD_NS = 20_000_000
# How long the node waits at start for its ~/plan helper process to offer the service, s.
PLAN_READY_TIMEOUT_S = 20.0
# Most poses in a run's ~/path (see start_run).
MAX_PATH_POSES = 100_000


def type_name(msg_type):
    """Return the ROS name of a message class, e.g. ``geometry_msgs/msg/PoseStamped``."""
    return f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'


class _RunLogger:
    """
    The logger of a run's end and its recording errors, chosen at each call.

    The node's while its context runs; after shutdown the node's logger can no longer reach
    /rosout, so the console's (``<node name>.run``).

    """

    def __init__(self, node):
        self._node = node

    def __getattr__(self, level):
        node = self._node
        logger = (node.get_logger() if node.context.ok()
                  else rclpy.logging.get_logger(node.get_name() + '.run'))
        return getattr(logger, level)


class OrientTrajNode(parameters.Gate, Node):
    """
    Stream an orientation trajectory and serve plans (README: The ROS 2 node).

    Parameters
    ----------
    shared : collection of str
        Override names from params-file sections for every node (``/**``): if they are not
        ours they are for other nodes, and are logged, not refused.
    said : sequence of str
        Lines to log once the parameters are accepted, before ``ready`` (e.g. the
        middleware's, see `middleware.use_profile`).
    **kwargs
        Passed to `rclpy.node.Node` (e.g. ``parameter_overrides``, ``cli_args``).

    Raises
    ------
    StartupError
        An invalid parameter at launch, with the one-line reason.

    """

    def __init__(self, shared=(), said=(), **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._control = threading.Lock()
        self._closing = False
        self._run_logger = _RunLogger(self)
        try:
            parameters.declare(self, shared)
            try:
                traj, notes = parameters.plan(self.values())
            except ot.OrientationError as err:
                raise StartupError(f'invalid parameters: {err}') from None
        except BaseException:
            # A refused start leaves no half-made node behind, whose parameter services would
            # answer for orient_traj no more.
            super().destroy_node()
            raise
        # What the ready line says: duration 0 is the least time, known once planned.
        planned = traj.duration
        del traj
        self._note(notes)
        self.add_pre_set_parameters_callback(parameters.coerced)
        self.add_on_set_parameters_callback(
            lambda changed: parameters.verdict(self.values(), changed,
                                               self.get_logger().warning))

        self._publishers_by_topic = {
            topic: self.create_publisher(msg_type, '~/' + topic, qos)
            for topic, msg_type, qos in TOPICS}
        self._topic_names = {topic: publisher.topic_name
                             for topic, publisher in self._publishers_by_topic.items()}
        self._run = None
        # The bag of the latest run; the streaming thread that writes to it is joined before
        # it is replaced, and writing to a closed one does nothing.
        self._recorder = None
        self._runs = 0
        self._waiting_for_clock = False
        control_group = MutuallyExclusiveCallbackGroup()
        # ~/plan is answered by a child process: see plan_server for why.
        self._plan_server = PlanServer(
            self.resolve_service_name('~/plan'), self.get_name(), self.get_namespace(),
            self.values(), self.get_parameter('use_sim_time').value)
        self.create_service(Trigger, '~/start', self.start_callback,
                            callback_group=control_group)
        self.create_service(Trigger, '~/stop', self.stop_callback, callback_group=control_group)
        # Wakes the streaming thread on every /clock update when use_sim_time is on.
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=1), min_backward=None,
                          on_clock_change=True),
            post_callback=self._clock_callback)
        self._wait_for_plan_server()
        values = self.values()
        for line in said:
            self.get_logger().info(line)
        length = f'{planned:g} s' + (' (least time)' if values['duration'] == 0 else '')
        self.get_logger().info(
            f'ready: {values["method"]}/{values["profile"]} from {clip(values["start"])}'
            f' to {clip(values["goal"])}, {length} at '
            f'{values["rate"]:g} Hz, mode {values["mode"]}'
            + ('' if values['autostart'] else '; call ~/start to stream'))
        policy = realtime.describe()
        if policy is not None:
            self.get_logger().info(f'real-time: streaming at {policy}; ~/plan answered at '
                                   'ordinary scheduling')
        if values['autostart']:
            if self._clock_missing():
                self._waiting_for_clock = True
                self.get_logger().info('use_sim_time: autostart waits for the first /clock')
            else:
                try:
                    self.start_run()
                except Exception as err:  # noqa: B902 - the node runs on; ~/start may retry
                    self.get_logger().error(f'autostart refused: {refused(err)}')

    def _wait_for_plan_server(self):
        # "ready" means ~/plan too (see PlanServer.wait_ready).
        deadline = time.monotonic() + PLAN_READY_TIMEOUT_S
        while not self._plan_server.wait_ready(0.1):
            if not (self.context.ok() and self._plan_server.is_alive()):
                return
            if time.monotonic() > deadline:
                self.get_logger().warning(
                    f'the ~/plan helper is not ready after {PLAN_READY_TIMEOUT_S:g} s; '
                    'going on without waiting for it')
                return

    # -- parameters -------------------------------------------------------------------

    def parameters_accepted(self):
        """Hand the parameters just accepted to the ~/plan helper (once it is started)."""
        server = getattr(self, '_plan_server', None)
        if server is not None:
            server.update(self.values())

    def values(self):
        """Return the current value of every orient_traj parameter, by name."""
        return parameters.values_of(self)

    def _note(self, notes):
        for note in notes:
            self.get_logger().warning(note)

    # -- runs -------------------------------------------------------------------------

    def topics(self):
        """Return (resolved topic name, type name, QoS profile) of every published topic."""
        return [(self._topic_names[topic], type_name(msg_type), qos)
                for topic, msg_type, qos in TOPICS]

    def _publish(self, topic, data, stamp_ns):
        # Every message leaves through here, serialized, with its stamp: the one place a
        # recorder of runs attaches to.
        self._publishers_by_topic[topic].publish(data)
        recorder = self._recorder
        if recorder is not None:
            # Only queues: the file is written by the recorder's own thread.
            recorder.write(self._topic_names[topic], data, stamp_ns)

    def start_run(self):
        """
        Plan a run with the current parameters and start streaming it.

        A run in progress ends first (as ``restarted``).

        Returns
        -------
        str
            What was started, for the log and ~/start's answer.

        Raises
        ------
        orient_traj.OrientationError
            If the current parameters do not plan (they were checked when set).
        RunError
            If use_sim_time is on and no /clock has arrived yet.

        """
        if self._clock_missing():
            raise RunError('use_sim_time is true but no /clock has arrived yet')
        with self._control:
            if self._closing:
                raise RunError('the node is shutting down')
            values = self.values()
            traj, _ = parameters.plan(values)  # its notes were logged when the values were set
            frame_id = values['frame_id']
            # Only the arrays are kept: the streamed messages are made a chunk at a time,
            # the path in one buffer, published once and dropped.
            forward = messages.stream(traj, frame_id)
            backward = (messages.stream(traj, frame_id, reverse=True)
                        if values['mode'] == 'pingpong' else forward)
            count = len(forward['pose'])
            placeholder = messages.Restamped.sentinel
            markers = messages.Restamped(
                messages.markers(frame_id, placeholder(0), traj.quaternions), 1)
            duration, positions, quaternions = traj.t[-1], traj.positions, traj.quaternions
            del traj  # t, α and V are not needed from here on
            # A longer run's ~/path holds MAX_PATH_POSES of its samples, evenly spaced, start
            # and goal included: it is drawn, and a Path of 2,000,000 poses would be copied
            # some five times on its way out (160 MB a copy, 650 MB with a long frame_id).
            kept = (np.arange(count, dtype=np.int64) if count <= MAX_PATH_POSES
                    else np.linspace(0, count - 1, MAX_PATH_POSES).round().astype(np.int64))
            path = messages.SerializedPath(frame_id, positions[kept], quaternions[kept])
            del positions, quaternions
            self._end_run('restarted')
            number = self._runs = self._runs + 1
            recorder = None
            if values['record_dir']:
                # Before the start is stamped, so that opening the bag does not eat the lead.
                recorder = Recorder(
                    os.path.expanduser(values['record_dir']), naming.run_name(), self.topics(),
                    values, ot.__version__, on_error=lambda text: self._run_logger.error(text))
            self._recorder = recorder
            start_ns = self.get_clock().now().nanoseconds + LEAD_NS
            run = Streamer(number, values, forward, backward, start_ns,
                           clock=self.get_clock(), publish=self._publish,
                           logger=self._run_logger, online=self.context.ok, recorder=recorder)
            data = path.stamped(start_ns, run.schedule.stamp(kept))
            del path  # its buffer, before rclpy and the recorder copy the bytes
            self._publish('path', data, start_ns)
            del data
            self._publish('markers', markers.stamped([start_ns]), start_ns)
            self._run = run
            run.start()
        message = (f'run {run.number} started: {run.count} samples at {values["rate"]:g} Hz '
                   f'over {duration:g} s, mode {values["mode"]}')
        if run.recorder is not None:
            message += (f', recording to {run.recorder.path}' if run.recorder.error is None
                        else ', not recording (see the error above)')
        self.get_logger().info(message)
        return message

    def stop_run(self):
        """End the run in progress, if any; return what was done."""
        with self._control:
            run = self._end_run('stopped')
        if run is None:
            return 'no run in progress'
        return f'run {run.number} stopped after {run.published} samples'

    def _end_run(self, why):
        run, self._run = self._run, None
        if run is not None and run.stop(why):
            return run
        return None

    def _clock_missing(self):
        # Simulated time stays 0 until the first /clock; a run stamped from 0 would burst out
        # all at once when the clock arrives.
        clock = self.get_clock()
        return clock.ros_time_is_active and clock.now().nanoseconds == 0

    def _clock_callback(self, jump):
        run = self._run
        if run is not None:
            run.wake()
        if self._waiting_for_clock and not self._clock_missing():
            self._waiting_for_clock = False
            try:
                self.start_run()
            except Exception as err:  # noqa: B902 - a clock callback must not raise
                self.get_logger().error(f'autostart refused: {refused(err)}')

    def destroy_node(self):
        """
        End the run in progress, then destroy the node.

        No executor may spin the node any more (see `spinning`); a clock jump or a call of
        `start_run` from another thread meanwhile starts no new run.

        """
        self._jump_handle.unregister()
        with self._control:
            self._closing = True
            self._end_run('shut down')
        self._plan_server.close()
        super().destroy_node()

    # -- services ---------------------------------------------------------------------

    def start_callback(self, request, response):
        """
        Answer ~/start: (re)start a run with the current parameters.

        Whatever stops the run from being built (bad parameters, no clock, no memory for
        it) is the answer's one-line message with ``success`` false; ~/start always answers.

        """
        try:
            response.message = self.start_run()
            response.success = True
        except Exception as err:  # noqa: B902 - any failure is the answer, not a silence
            response.message = refused(err)
            response.success = False
            self.get_logger().error(f'~/start refused: {response.message}')
        return response

    def stop_callback(self, request, response):
        """Answer ~/stop: end the run in progress."""
        response.message = self.stop_run()
        response.success = True
        return response
