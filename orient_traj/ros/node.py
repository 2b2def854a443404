"""The orient_traj ROS 2 node: parameters, fixed-rate streaming, recording, the services."""
import os
import sys
import tempfile
import threading
import time

from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped
from nav_msgs.msg import Path
import numpy as np
import orient_traj as ot
from orient_traj.bag import naming
from orient_traj.bag.writer import Recorder
from orient_traj.errors import clip
from orient_traj.ros import arguments, messages, middleware, params, realtime, spinning
from orient_traj.ros.plan_server import PlanServer
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

NODE_NAME = 'orient_traj'
RCLError = rclpy_implementation.RCLError
UnknownROSArgsError = rclpy_implementation.UnknownROSArgsError
NS_PER_S = messages.NS_PER_S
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
STREAMED = ('pose', 'orientation', 'twist')
# Time from ~/start to sample 0, so that the path, the markers and the streaming thread's
# start-up do not make the first samples late.
LEAD_NS = 20_000_000
# A run that fell behind (Fast DDS held a write while it opened another participant's
# shared-memory port, see `middleware`; or the machine stalled) sends its backlog BURST
# samples at a time, CATCH_UP times faster than the rate, until it is on schedule again.
# All at once, hundreds of samples overflow the transport's queues, and with keep-last-10
# the middleware cannot resend what it dropped. Stamps stay those of the schedule; a
# simulated clock's jumps are followed at once, as before.
BURST = 10
CATCH_UP = 4
# How long the streaming thread waits on a simulated clock before looking again; every
# /clock update wakes it sooner.
SIM_POLL_S = 0.1
# How often the main loop looks whether a signal has shut the context down, s.
SPIN_CHECK_S = 0.1
# How long the node waits at start for its ~/plan helper process to offer the service, s.
PLAN_READY_TIMEOUT_S = 20.0
# Most poses in a run's ~/path (see start_run).
MAX_PATH_POSES = 100_000


class StartupError(Exception):
    """The node cannot start: the message is the one line to log."""


class RunError(RuntimeError):
    """A run cannot start now: the message says why."""


def refused(err):
    """
    Return the one line that says why a run could not be built.

    Parameters
    ----------
    err : Exception
        What `OrientTrajNode.start_run` raised.

    Returns
    -------
    str
        The reason of a refusal of ours as it is; any other failure named by its type.

    """
    if isinstance(err, (ot.OrientationError, RunError)):
        return str(err)
    if isinstance(err, MemoryError):
        return 'not enough memory to build the run (see README Limits)'
    text = ' '.join(str(err).split())
    return f'the run could not be built: {type(err).__name__}' + (
        f': {clip(text)}' if text else '')


def type_name(msg_type):
    """Return the ROS name of a message class, e.g. ``geometry_msgs/msg/PoseStamped``."""
    return f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'


class _Run:
    """One run: the plan, its serialized messages and the state of its streaming thread."""

    def __init__(self, number, values, forward, backward):
        self.number = number
        self.values = values
        self.forward = forward
        self.backward = backward
        self.count = len(forward['pose'])
        self.total = self.count if values['mode'] == 'once' else None
        self.schedule = None
        self.thread = None
        self.wake = threading.Event()
        self.end = None
        self.published = 0
        self.late = 0
        self.recorder = None


class OrientTrajNode(Node):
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
        try:
            self._declare_parameters(shared)
            try:
                _, notes = params.plan(self.values())
            except ot.OrientationError as err:
                raise StartupError(f'invalid parameters: {err}') from None
        except BaseException:
            # A refused start leaves no half-made node behind, whose parameter services would
            # answer for orient_traj no more.
            super().destroy_node()
            raise
        self._note(notes)
        self.add_pre_set_parameters_callback(self._coerce_callback)
        self.add_on_set_parameters_callback(self._check_callback)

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
        self.get_logger().info(
            f'ready: {values["method"]}/{values["profile"]} from {clip(values["start"])}'
            f' to {clip(values["goal"])}, {values["duration"]:g} s at '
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

    def _declare_parameters(self, shared):
        # Launch values are read here rather than by declare_parameter so that an integer
        # (-p rate:=50) or an empty list, whose type ROS cannot infer, is accepted, and any
        # other mismatch becomes one line instead of an exception.
        overrides = self._parameter_overrides
        # ROS ignores overrides nobody declares: a misspelt name, or goal.quaternion from an
        # unquoted `goal: {quaternion: [...]}`, would silently run the default instead.
        for name in sorted(overrides):
            if name in params.SPECS or self.has_parameter(name):
                continue
            reason = params.unknown_rule(name, overrides[name].value)
            # goal.quaternion is our goal mistyped even in a section for every node: it would
            # start with the default goal.
            if name not in shared or name.partition('.')[0] in params.ORIENTATIONS:
                raise StartupError('invalid parameters: ' + reason)
            self.get_logger().warning(f'ignored (from a section for every node): {reason}')
        for name in params.NAMES:
            value = params.default(name)
            if name in overrides:
                value = params.coerce(overrides[name])
                reason = params.refusal(value)
                if reason:
                    raise StartupError('invalid parameters: ' + reason)
            self.declare_parameter(name, value.type_, params.descriptor(name),
                                   ignore_override=True)
            result = self.set_parameters([value])[0]
            if not result.successful:
                raise StartupError(f'invalid parameters: {name}: {result.reason}')

    def set_parameters(self, parameter_list):
        """
        Set parameters one at a time, as `rclpy.node.Node.set_parameters` does.

        Each goes through `set_parameters_atomically`, so that a value of the wrong type or
        out of range is refused in our words.

        """
        return [self.set_parameters_atomically([parameter]) for parameter in parameter_list]

    def set_parameters_atomically(self, parameter_list):
        """
        Set parameters all or none, as `rclpy.node.Node.set_parameters_atomically` does.

        The parameter services call this too. A value of the wrong type or out of its
        descriptor's range is refused here with `params.refusal` (the name, the rule, the
        value), before rclpy's own check, whose reason names neither; the descriptors keep
        their static types and ranges for ``ros2 param describe``.

        """
        for parameter in parameter_list:
            if isinstance(parameter, Parameter):
                reason = params.refusal(params.coerce(parameter))
                if reason:
                    return SetParametersResult(successful=False, reason=reason)
        result = super().set_parameters_atomically(parameter_list)
        server = getattr(self, '_plan_server', None)
        if result.successful and server is not None:
            server.update(self.values())
        return result

    def values(self):
        """Return the current value of every orient_traj parameter, by name."""
        return {name: self.get_parameter(name).value for name in params.NAMES}

    def _coerce_callback(self, parameters):
        return [params.coerce(parameter) for parameter in parameters]

    def _check_callback(self, parameters):
        values = self.values()
        values.update((p.name, p.value) for p in parameters if p.name in values)
        try:
            _, notes = params.plan(values)
        except ot.OrientationError as err:
            return SetParametersResult(successful=False, reason=str(err))
        self._note(notes)
        return SetParametersResult(successful=True)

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
            traj, _ = params.plan(values)  # its notes were logged when the values were set
            frame_id = values['frame_id']
            # Only the arrays are kept: the streamed messages are made a chunk at a time,
            # the path in one buffer, published once and dropped.
            forward = messages.stream(traj, frame_id)
            backward = (messages.stream(traj, frame_id, reverse=True)
                        if values['mode'] == 'pingpong' else forward)
            run = _Run(self._runs + 1, values, forward, backward)
            placeholder = messages.Restamped.sentinel
            markers = messages.Restamped(
                messages.markers(frame_id, placeholder(0), traj.quaternions), 1)
            duration, positions, quaternions = traj.t[-1], traj.positions, traj.quaternions
            del traj  # t, α and V are not needed from here on
            # A longer run's ~/path holds MAX_PATH_POSES of its samples, evenly spaced, start
            # and goal included: it is drawn, and a Path of 2,000,000 poses would be copied
            # some five times on its way out (160 MB a copy, 650 MB with a long frame_id).
            kept = (np.arange(run.count, dtype=np.int64) if run.count <= MAX_PATH_POSES
                    else np.linspace(0, run.count - 1, MAX_PATH_POSES).round().astype(np.int64))
            path = messages.SerializedPath(frame_id, positions[kept], quaternions[kept])
            del positions, quaternions
            self._end_run('restarted')
            self._runs = run.number
            if values['record_dir']:
                # Before the start is stamped, so that opening the bag does not eat the lead.
                run.recorder = Recorder(
                    os.path.expanduser(values['record_dir']), naming.run_name(), self.topics(),
                    values, ot.__version__, on_error=lambda text: self._run_logger().error(text))
            self._recorder = run.recorder
            start_ns = self.get_clock().now().nanoseconds + LEAD_NS
            run.schedule = messages.Schedule(start_ns, values['rate'])
            data = path.stamped(start_ns, run.schedule.stamp(kept))
            del path  # its buffer, before rclpy and the recorder copy the bytes
            self._publish('path', data, start_ns)
            del data
            self._publish('markers', markers.stamped([start_ns]), start_ns)
            run.thread = threading.Thread(target=self._stream, args=(run,),
                                          name=f'orient_traj run {run.number}', daemon=True)
            self._run = run
            run.thread.start()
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
        if run is not None and run.thread.is_alive():
            if run.end is None:
                run.end = why
            run.wake.set()
            run.thread.join()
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
            run.wake.set()
        if self._waiting_for_clock and not self._clock_missing():
            self._waiting_for_clock = False
            try:
                self.start_run()
            except Exception as err:  # noqa: B902 - a clock callback must not raise
                self.get_logger().error(f'autostart refused: {refused(err)}')

    def _run_logger(self):
        # After shutdown the node's logger can no longer reach /rosout; say it on the console.
        return (self.get_logger() if self.context.ok()
                else rclpy.logging.get_logger(self.get_name() + '.run'))

    def _stream(self, run):
        try:
            self._stream_samples(run)
        except Exception as err:  # noqa: B902 - the run ends; the node and its services stay
            if self.context.ok():
                run.end = f'ended by an error: {refused(err)}'
            else:
                # SIGINT shut the context down under the thread before destroy_node could
                # stop it.
                run.end = 'shut down'
        finally:
            if run.recorder is not None:
                run.recorder.close()
        schedule, j = run.schedule, run.published
        span = (schedule.stamp(j - 1) - schedule.start_ns) / NS_PER_S if j else 0.0
        logger = self._run_logger()
        say = logger.error if run.end.startswith('ended by an error') else logger.info
        say(f'run {run.number} {run.end}: {j} samples published, span {span:.6f} s, '
            f'{run.late} late ticks')
        recorder = run.recorder
        if recorder is not None:
            line = (f'run {run.number} recorded {recorder.message_count} messages in '
                    f'{recorder.path}')
            if recorder.error is None:
                logger.info(line)
            else:
                logger.warning(line + f' (recording stopped at the error above; '
                               f'{recorder.lost_count} messages lost to it)')

    def _stream_samples(self, run):
        clock = self.get_clock()
        schedule, count, total = run.schedule, run.count, run.total
        pingpong = run.values['mode'] == 'pingpong'
        # Behind schedule by more than a burst, the backlog goes out a burst at a time,
        # CATCH_UP times faster than the rate (see CATCH_UP).
        pause_s = BURST / (CATCH_UP * run.values['rate'])
        j = 0
        while run.end is None:
            run.wake.clear()
            now = clock.now().nanoseconds
            last = schedule.due(now)
            if total is not None:
                last = min(last, total - 1)
            if last > j:
                run.late += 1
            catching_up = last - j >= BURST and not clock.ros_time_is_active
            if catching_up:
                last = j + BURST - 1
            while j <= last:
                cycle, i = divmod(j, count)
                rows = run.backward if pingpong and cycle % 2 else run.forward
                stamp_ns = schedule.stamp(j)
                for topic in STREAMED:
                    self._publish(topic, rows[topic].stamped(i, stamp_ns), stamp_ns)
                j += 1
                run.published = j
            if j == total:
                run.end = 'completed'
                return
            if catching_up:
                timeout = pause_s
            elif clock.ros_time_is_active:
                timeout = SIM_POLL_S
            else:
                timeout = (schedule.stamp(j) - clock.now().nanoseconds) / NS_PER_S
            if timeout > 0:
                run.wake.wait(timeout)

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


def main(args=None):
    """
    Run the node until SIGINT or shutdown; return the exit status (0, or 2 at bad input).

    Parameters
    ----------
    args : list of str, optional
        Command-line arguments (``--ros-args ...``); default `sys.argv`.

    """
    argv = sys.argv if args is None else args
    try:
        shared = arguments.check(argv)
        # Before rclpy.init: Fast DDS reads its profile once, and the ~/plan helper
        # inherits the choice.
        said = middleware.use_profile()
        _init(argv)
    except ot.OrientationError as err:
        print(f'orient_traj_node: {err}', file=sys.stderr)
        return 2
    except UnknownROSArgsError as err:
        print(f'orient_traj_node: --ros-args: rcl does not know these arguments: '
              f'{clip(str(err))}', file=sys.stderr)
        return 2
    except RCLError as err:
        # What arguments.check does not foresee: rcl's message, without its trace.
        print(f'orient_traj_node: {str(err).split(", at ")[0]}', file=sys.stderr)
        return 2
    node = executor = None
    status = 0
    try:
        # Said with the node's start, so that a refused start stays one line.
        node = OrientTrajNode(shared, said=[said] if said else [])
        executor = MultiThreadedExecutor(num_threads=3)
        executor.add_node(node)
        # Not executor.spin(): a SIGINT/SIGTERM that shuts the context down while the
        # executor rebuilds its wait set can leave spin() waiting for ever (a race in
        # rclpy's executors); a bounded wait looks at the context again.
        while rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_CHECK_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (StartupError, ParameterException) as err:
        rclpy.logging.get_logger(NODE_NAME).error(str(err))
        status = 2
    except RCLError:
        if rclpy.ok():
            raise
        # A signal shut the context down while the node was still starting: just end.
    finally:
        try:
            if executor is not None:
                # Callbacks still running in the executor's pool must end before the node.
                spinning.settle(executor)
            if node is not None:
                node.destroy_node()
        except RuntimeError as err:
            # Destroying the node under a running callback could crash the process, which
            # is ending anyway.
            rclpy.logging.get_logger(NODE_NAME).warning(f'node left as it is: {err}')
        finally:
            rclpy.try_shutdown()
    return status


def _init(argv):
    """Call `rclpy.init` with stderr held: rcl prints a line of its own before it fails."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:
        rclpy.init(args=argv)
        return
    with tempfile.TemporaryFile() as said:
        os.dup2(said.fileno(), 2)
        try:
            rclpy.init(args=argv)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        said.seek(0)
        os.write(2, said.read())
