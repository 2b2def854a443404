"""The orient_traj ROS 2 node, wired: its topics, services, clock, runs and ~/plan helper."""
import math
import os
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped
from nav_msgs.msg import Path
import numpy as np
import orient_traj as ot
from orient_traj.bag import naming
from orient_traj.bag.recorder import Recorder
from orient_traj.errors import clip, shown_path
from orient_traj.ros import messages, parameters, realtime
from orient_traj.ros.follow import Follower, goal_of
from orient_traj.ros.parameters import StartupError
from orient_traj.ros.plan_server import PlanServer
from orient_traj.ros.streamer import refused, RunError, Streamer
from orient_traj.text import format_orientation, parse_spec
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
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
# Most points of each axis trace in the ~/markers of a goal followed.
FOLLOWED_TRACE_POINTS = 250
# How often /diagnostics is published, s.
DIAGNOSTICS_PERIOD_S = 1.0
# How long ~/start waits for a goal it asked to follow to be planned, s.
FOLLOW_TIMEOUT_S = 5.0
# Bad goals are said at most once in this long, s, each line with the count of those dropped
# since the last one: a publisher gone wrong may send thousands a second.
DROPPED_PERIOD_S = 1.0
# How often a callback waiting for a plan made on a thread of its own looks whether the node
# is shutting down, s: a plan of 2,000,000 samples takes a second or more, and SIGINT must
# not wait for it (see OrientTrajNode.planned).
SHUTDOWN_POLL_S = 0.02
GOAL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def path_rows(count):
    """
    Index the samples of a plan of `count` that its ``~/path`` holds.

    Every one up to MAX_PATH_POSES, else MAX_PATH_POSES of them, evenly spaced, start and
    goal included: the path is drawn, and a Path of 2,000,000 poses would be copied some
    five times on its way out (160 MB a copy, 650 MB with a long frame_id).
    """
    if count <= MAX_PATH_POSES:
        return np.arange(count, dtype=np.int64)
    return np.linspace(0, count - 1, MAX_PATH_POSES).round().astype(np.int64)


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
        # Calls of stop_run so far: a run built meanwhile does not start.
        self._stops = 0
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
        self.add_on_set_parameters_callback(self._verdict)

        self._publishers_by_topic = {
            topic: self.create_publisher(msg_type, '~/' + topic, qos)
            for topic, msg_type, qos in TOPICS}
        self._topic_names = {topic: publisher.topic_name
                             for topic, publisher in self._publishers_by_topic.items()}
        self._run = None
        # The run that streamed last (the run in progress, or the one that ended last).
        self._last_run = None
        # The goal text being followed, set as the goal parameter without planning again.
        self._followed_text = None
        # The layout and the serialized ~/markers of followed plans (publish_plan).
        self._sphere_view = None
        # Diagnostics: late ticks counted at the last report, and the last recording error.
        self._late_reported = 0
        # The bag of the latest run; the streaming thread that writes to it is joined before
        # it is replaced, and writing to a closed one does nothing.
        self._recorder = None
        self._runs = 0
        self._waiting_for_clock = False
        #: Bad goals dropped since the node started (see goal_dropped).
        self.goals_dropped = 0
        # Those dropped since the last line said one, and when it was said (monotonic s).
        self._dropped_unsaid = 0
        self._dropped_said = -math.inf
        # ~/plan is answered by a child process: see plan_server for why.
        self._plan_server = PlanServer(
            self.resolve_service_name('~/plan'), self.get_name(), self.get_namespace(),
            self.values(), self.get_parameter('use_sim_time').value)
        # Each in a group of its own: ~/stop is answered while ~/start waits for a goal to
        # be planned (start_run and stop_run take turns on the node's control lock).
        self.create_service(Trigger, '~/start', self.start_callback,
                            callback_group=MutuallyExclusiveCallbackGroup())
        self.create_service(Trigger, '~/stop', self.stop_callback,
                            callback_group=MutuallyExclusiveCallbackGroup())
        self._follower = Follower(self)
        self.create_subscription(PoseStamped, '~/goal', self.goal_callback, GOAL_QOS,
                                 callback_group=MutuallyExclusiveCallbackGroup())
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics,
                          callback_group=MutuallyExclusiveCallbackGroup())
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
            self.get_logger().info(f'real-time: streaming at {policy}; ~/plan answered and '
                                   'goals planned at ordinary scheduling')
        if values['autostart']:
            if self._clock_missing():
                self._waiting_for_clock = True
                self.get_logger().info('use_sim_time: autostart waits for the first /clock')
            else:
                try:
                    self.start_run()
                except Exception as err:  # noqa: B902 - the node runs on; ~/start may retry
                    self._autostart_refused(err)

    def _wait_for_plan_server(self):
        # "ready" means ~/plan too (see PlanServer.wait_ready), and a goal is planned at
        # once (the planner process of goals has started).
        deadline = time.monotonic() + PLAN_READY_TIMEOUT_S
        while not self._plan_server.wait_ready(0.1):
            if not (self.context.ok() and self._plan_server.is_alive()):
                return
            if time.monotonic() > deadline:
                self.get_logger().warning(
                    f'the ~/plan helper is not ready after {PLAN_READY_TIMEOUT_S:g} s; '
                    'going on without waiting for it')
                return
        if not self._follower.wait_ready(max(0.0, deadline - time.monotonic())):
            self.get_logger().warning(
                f'the planner process of goals is not ready after {PLAN_READY_TIMEOUT_S:g} '
                's; going on without waiting for it')

    # -- parameters -------------------------------------------------------------------

    def parameters_accepted(self):
        """Hand the parameters just accepted to the ~/plan helper (once it is started)."""
        server = getattr(self, '_plan_server', None)
        if server is not None:
            server.update(self._resolved(self.values()))

    def _verdict(self, changed):
        # A goal being followed was checked as it came (and planned): set as it is.
        if (len(changed) == 1 and changed[0].name == 'goal'
                and changed[0].value == self._followed_text):
            return SetParametersResult(successful=True)
        values, current, notes = self.values(), self.current(), []
        try:
            result = self.planned(lambda: parameters.verdict(values, changed, notes.append,
                                                             current=current))
        except RunError as err:
            return SetParametersResult(successful=False, reason=str(err))
        # Logged here: a check given up at a shutdown says nothing from its thread.
        for line in notes:
            self.get_logger().warning(line)
        return result

    def planned(self, make):
        """
        Return ``make()``, made on a thread of its own while the caller waits for it.

        A plan of a long run takes a second or more: the executor's thread waiting for it
        answers a shutdown at once (its callback ends; SIGINT is not held up by the plan,
        which touches nothing of ROS and is dropped).

        Raises
        ------
        RunError
            If the node shuts down before `make` returns; else what `make` raised.

        """
        done = threading.Event()
        made = {}

        def work():
            try:
                made['value'] = make()
            except BaseException as err:  # noqa: B902 - raised again in the caller's thread
                made['error'] = err
            finally:
                done.set()

        threading.Thread(target=work, name='orient_traj plan', daemon=True).start()
        while not done.wait(SHUTDOWN_POLL_S):
            if self._shutting_down():
                raise RunError('the node is shutting down')
        if 'error' in made:
            raise made['error']
        return made['value']

    def current(self):
        """Return the last published orientation (x, y, z, w), or None before any sample."""
        run = self._last_run
        last = None if run is None else run.last
        if last is None:
            return None
        rows, i = last
        return np.array(rows['state'](i)[1], dtype=float)

    def _run_ended(self):
        # With start: current, ~/plan starts where the run ended, not where it stood when
        # the parameters were last set.
        if self.context.ok() and self.values()['start'].strip() == parameters.CURRENT:
            self.parameters_accepted()

    def _resolved(self, values):
        """Return `values` with ``start: current`` written as the orientation it stands for."""
        if values['start'].strip() != parameters.CURRENT:
            return values
        current = self.current()
        return dict(values, start=format_orientation(
            np.array([0.0, 0.0, 0.0, 1.0]) if current is None else current))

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

    def start_run(self, goal=None, source=None):
        """
        Plan a run with the current parameters and start streaming it.

        A run in progress ends first (as ``restarted``).

        Parameters
        ----------
        goal : array_like, shape (4,), optional
            A goal to follow from rest: the run goes from the last published orientation
            (before any run, from ``start``) straight to it, and the ``goal`` parameter is
            set to it.
        source : str, optional
            What asked for `goal` (``goal`` or ``start``), for the log.

        Returns
        -------
        str
            What was started, for the log and ~/start's answer.

        Raises
        ------
        orient_traj.OrientationError
            If the current parameters do not plan (they were checked when set).
        RunError
            If use_sim_time is on and no /clock has arrived yet, or the node shuts down or
            ~/stop is called while the run is planned.

        """
        if self._clock_missing():
            raise RunError('use_sim_time is true but no /clock has arrived yet')
        if self._closing:
            raise RunError('the node is shutting down')
        stops = self._stops
        values = self.values()
        current = self.current()
        # Off the lock of runs: ~/stop and a shutdown do not wait for the plan.
        forward, backward, markers, duration, kept, path = self.planned(
            lambda: self._built(values, current, goal))
        with self._control:
            if self._closing:
                raise RunError('the node is shutting down')
            if self._stops != stops:
                raise RunError('~/stop was called while the run was planned: it is not started')
            self._end_run('restarted')
            number = self._runs = self._runs + 1
            recorder = None
            try:
                if values['record_dir']:
                    # Before the start is stamped, so that opening the bag does not eat the
                    # lead.
                    recorder = Recorder(
                        os.path.expanduser(values['record_dir']), naming.run_name(),
                        self.topics(), values, ot.__version__,
                        on_error=lambda text: self._run_logger.error(text))
                self._recorder = recorder
                start_ns = self.get_clock().now().nanoseconds + LEAD_NS
                run = Streamer(number, values, forward, backward, start_ns,
                               clock=self.get_clock(), publish=self._publish,
                               logger=self._run_logger, online=self.context.ok,
                               recorder=recorder, ended=self._run_ended)
                data = path.stamped(start_ns, run.schedule.stamp(kept))
                del path  # its buffer, before rclpy and the recorder copy the bytes
                self._publish('path', data, start_ns)
                del data
                self._publish('markers', markers.stamped([start_ns]), start_ns)
                self._late_reported = 0
                run.start()
            except BaseException:
                # A run that never started (a shutdown under it, say) leaves no bag.
                if recorder is not None:
                    recorder.discard()
                raise
            # Once its thread runs: the follower of goals plans from a running run only.
            self._run = self._last_run = run
        message = (f'run {run.number} started: {run.count} samples at {values["rate"]:g} Hz '
                   f'over {duration:g} s, mode {values["mode"]}')
        if goal is not None:
            message += f', to the goal from {"~/goal" if source == "goal" else "~/start"}'
            self.followed(goal)
        if run.recorder is not None:
            message += (f', recording to {shown_path(run.recorder.path)}'
                        if run.recorder.error is None
                        else ', not recording (see the error above)')
        self.get_logger().info(message)
        return message

    @staticmethod
    def _built(values, current, goal):
        """Plan a run and make what it streams: (forward, backward, markers, D, kept, path)."""
        if goal is None:
            # Its notes were logged when the values were set.
            traj, _ = parameters.plan(values, current=current)
        else:
            traj, _ = parameters.plan(dict(values, waypoints=[]), start=current, goal=goal,
                                      current=current)
        frame_id = values['frame_id']
        # Only the arrays are kept: the streamed messages are made a chunk at a time, the
        # path in one buffer, published once and dropped.
        forward = messages.stream(traj, frame_id)
        backward = (messages.stream(traj, frame_id, reverse=True)
                    if values['mode'] == 'pingpong' else forward)
        placeholder = messages.Restamped.sentinel
        markers = messages.Restamped(
            messages.markers(frame_id, placeholder(0), traj.quaternions), 1)
        duration, positions, quaternions = traj.t[-1], traj.positions, traj.quaternions
        del traj  # t, α and V are not needed from here on
        kept = path_rows(len(forward['pose']))
        path = messages.SerializedPath(frame_id, positions[kept], quaternions[kept])
        return forward, backward, markers, duration, kept, path

    def followed(self, goal):
        """Set the ``goal`` parameter to `goal` (x, y, z, w), a goal being followed."""
        text = format_orientation(goal)
        self._followed_text = text
        try:
            self.set_parameters([Parameter('goal', value=text)])
        finally:
            self._followed_text = None

    def publish_plan(self, positions, quaternions, stamps_ns):
        """Publish ``~/path`` and ``~/markers`` of the plan being followed, from now on."""
        frame_id = self._run.values['frame_id'] if self._run is not None else \
            self.values()['frame_id']
        kept = path_rows(len(quaternions))
        first = int(stamps_ns[0])
        data = messages.SerializedPath(frame_id, positions[kept], quaternions[kept]).stamped(
            first, np.asarray(stamps_ns)[kept])
        self._publish('path', data, first)
        # Thinner traces than a run's, of evenly spaced samples (repeated in a shorter plan),
        # start and goal included: a goal may come at 10 Hz, and one layout serves every
        # plan (messages.SphereView).
        if self._sphere_view is None or self._sphere_view[0] != frame_id:
            self._sphere_view = frame_id, messages.SphereView(frame_id, FOLLOWED_TRACE_POINTS)
        traced = np.linspace(0, len(quaternions) - 1,
                             FOLLOWED_TRACE_POINTS).round().astype(np.int64)
        self._publish('markers', self._sphere_view[1].stamped(quaternions[traced], first),
                      first)

    def cycle_rows(self, values, goal):
        """Return the (forward, backward) rows of the run's cycle with `goal` as its end."""
        run = self._run
        # start: current stands for where the run itself began, not where it is now.
        began = None if run is None else np.array(run.forward['state'](0)[1], dtype=float)

        def make():
            traj, _ = parameters.plan(values, goal=goal, current=began)
            if traj.quaternions[-1] @ goal < 0:
                # The sign the followed plan ends with: no flip of q at the hand-over.
                traj.quaternions *= -1
            frame_id = values['frame_id']
            return (messages.stream(traj, frame_id),
                    messages.stream(traj, frame_id, reverse=True))

        return self.planned(make)

    def stop_run(self):
        """End the run in progress, if any; return what was done."""
        with self._control:
            self._stops += 1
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
                self._autostart_refused(err)

    def _autostart_refused(self, err):
        if self.context.ok():
            self.get_logger().error(f'autostart refused: {refused(err)}')
        else:
            # SIGINT or SIGTERM came while the run was built: no error of the run's.
            self.get_logger().info('autostart: shut down before the run started')

    def close(self):
        """
        End the run in progress (its bag finished) and the helper processes; once only.

        No executor may spin the node any more (see `spinning`); a clock jump or a call of
        `start_run` from another thread meanwhile starts no new run. What is left then is
        the middleware's part: `destroy_node`.

        """
        if self._closing:
            return
        self._jump_handle.unregister()
        with self._control:
            self._closing = True
            self._end_run('shut down')
            # Its run closed it; a run that failed to start may not have.
            if self._recorder is not None:
                self._recorder.close()
        # After the run: a goal being planned finds it ended, and starts none.
        self._follower.close()
        self._plan_server.close()

    def destroy_node(self):
        """End the node's work (`close`), then destroy the node."""
        self.close()
        super().destroy_node()

    # -- services ---------------------------------------------------------------------

    def start_callback(self, request, response):
        """
        Answer ~/start: start a run with the current parameters, or follow ``goal``.

        While a run streams, the rest of it is replaced from the current state to the
        ``goal`` parameter (README, Following goals). Whatever stops the run from being
        built (bad parameters, no clock, no memory for it) is the answer's one-line message
        with ``success`` false; ~/start always answers.

        """
        try:
            run = self._run
            if run is not None and run.end is None:
                received = self.get_clock().now().nanoseconds
                goal = parse_spec(self.values()['goal'], name='goal').quaternion
                followed = self._follower.follow(goal, 'start', received)
                deadline = time.monotonic() + FOLLOW_TIMEOUT_S
                while not followed.done.wait(SHUTDOWN_POLL_S):
                    if self._shutting_down():
                        raise RunError('the node is shutting down')
                    if time.monotonic() > deadline:
                        raise RunError(
                            f'the goal was not planned within {FOLLOW_TIMEOUT_S:g} s')
                if not followed.success:
                    raise RunError(followed.message)
                response.message = followed.message
            else:
                response.message = self.start_run()
            response.success = True
        except Exception as err:  # noqa: B902 - any failure is the answer, not a silence
            response.success = False
            if self._shutting_down():
                # SIGINT or SIGTERM came while the run was built: no error of the run's.
                response.message = 'the node is shutting down'
                self._run_logger.info('~/start: shut down before the run started')
            else:
                response.message = refused(err)
                self.get_logger().error(f'~/start refused: {response.message}')
        return response

    def _shutting_down(self):
        return self._closing or not self.context.ok()

    def goal_callback(self, msg):
        """Follow a goal from ~/goal: from the current state while a run streams."""
        received = self.get_clock().now().nanoseconds
        # The frame of the run streaming, whatever frame_id has been set to since it began.
        run = self._run
        frame_id = (run.values['frame_id'] if run is not None and run.end is None
                    else self.get_parameter('frame_id').value)
        try:
            goal = goal_of(msg, frame_id)
        except ot.OrientationError as err:
            self.goal_dropped(err)
            return
        self._follower.follow(goal, 'goal', received, msg.header.frame_id)

    def goal_dropped(self, err):
        """
        Count a bad goal; say it unless one was said within `DROPPED_PERIOD_S`.

        A line said after others were held back ends with how many were.
        """
        self.goals_dropped += 1
        now = time.monotonic()
        if now - self._dropped_said < DROPPED_PERIOD_S:
            self._dropped_unsaid += 1
            return
        held, self._dropped_unsaid, self._dropped_said = self._dropped_unsaid, 0, now
        self.get_logger().warning(
            f'goal dropped: {err}' + (f' ({held} more dropped since the last line)' if held
                                      else ''))

    def publish_diagnostics(self):
        """Publish the stream's health on /diagnostics (README, Diagnostics)."""
        run = self._last_run
        streaming = run is not None and run is self._run and run.end is None
        late = run.late if run is not None else 0
        new_late = late - self._late_reported
        self._late_reported = late
        recorder = run.recorder if run is not None else None
        error = recorder.error if recorder is not None else None
        level, message = DiagnosticStatus.OK, 'streaming on schedule' if streaming else 'idle'
        if error is not None:
            level, message = DiagnosticStatus.WARN, f'recording failed: {error}'
        elif streaming and new_late:
            level, message = DiagnosticStatus.WARN, \
                f'behind schedule: {new_late} late ticks in the last {DIAGNOSTICS_PERIOD_S:g} s'
        rate = run.values['rate'] if run is not None else self.values()['rate']
        if recorder is None:
            recording = 'off'
        elif error is not None:
            recording = f'failed: {error}'
        else:
            recording = recorder.path
        pairs = {
            'state': 'streaming' if streaming else 'idle',
            'run': str(run.number) if run is not None else '0',
            'rate': f'{rate:g}',
            'samples_published': str(run.published if run is not None else 0),
            'late_ticks': str(late),
            'max_lateness_ms': f'{(run.max_lateness_ns if run is not None else 0) / 1e6:.3f}',
            'retargets': str(run.retargets if run is not None else 0),
            'goals_superseded': str(self._follower.superseded),
            'goals_dropped': str(self.goals_dropped),
            'recording': recording,
        }
        status = DiagnosticStatus(level=level, name=f'orient_traj: {self.get_name()}',
                                  message=message, hardware_id=self.get_fully_qualified_name(),
                                  values=[KeyValue(key=k, value=v) for k, v in pairs.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)

    def stop_callback(self, request, response):
        """Answer ~/stop: end the run in progress."""
        response.message = self.stop_run()
        response.success = True
        return response
