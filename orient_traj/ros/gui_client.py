"""
The GUI's client of a running node: its stream and diagnostics in; goals, runs, parameters out.

:class:`LiveClient` spins a node of its own (``orient_traj_gui``) in a context of its own on a
thread of its own, so that the page never waits on ROS: callbacks only append to bounded
buffers, which the page reads (:meth:`LiveClient.snapshot`) at its own pace. Commands return
at once with a future-like :class:`Answer` that the page may wait on with a timeout.
"""
import struct
import threading
import time

import numpy as np

# The most samples kept: the last 20 s of a 1 kHz stream.
MAX_KEPT = 20_000
SERVICE_WAIT_S = 2.0
CALL_TIMEOUT_S = 10.0


class Answer:
    """What a command got: ``ok`` and the node's ``message`` (or why there was none)."""

    def __init__(self):
        self._done = threading.Event()
        self.ok = False
        self.message = 'no answer yet'

    def give(self, ok, message):
        """Record the answer."""
        self.ok, self.message = ok, message
        self._done.set()

    def wait(self, timeout=CALL_TIMEOUT_S):
        """Wait for the answer; return ``(ok, message)`` (a time-out is not ok)."""
        if not self._done.wait(timeout):
            return False, f'no answer within {timeout:g} s'
        return self.ok, self.message


def _stamp_and_offset(data, skip):
    """
    Return the stamp (s) and the offset of the doubles `skip` bytes after a message's header.

    `data` is the CDR of a ``*Stamped`` message (little endian): the stamp after the 4-byte
    encapsulation, the frame id, then doubles aligned to 8 from the end of the encapsulation.
    Read so, a 1 kHz stream costs a few microseconds a message, not a deserialization.
    """
    sec, nanosec, length = struct.unpack_from('<iII', data, 4)
    first = 4 + ((12 + length + 7) & ~7) + skip
    return sec + nanosec * 1e-9, first


class _Ring:
    """The last `size` rows of `width` numbers, with their stamps and arrival times."""

    def __init__(self, size, width):
        self.t = np.zeros(size)
        self.arrival = np.zeros(size)
        self.values = np.zeros((size, width))
        self.count = 0

    def add(self, stamp, values):
        i = self.count % len(self.t)
        self.t[i], self.arrival[i] = stamp, time.time()
        self.values[i] = values
        self.count += 1

    def last(self, seconds):
        """Return t, arrival, values of the rows of the last `seconds` (by stamp), in order."""
        n = min(self.count, len(self.t))
        if not n:
            return self.t[:0], self.arrival[:0], self.values[:0]
        order = (np.arange(self.count - n, self.count)) % len(self.t)
        t = self.t[order]
        keep = t >= t[-1] - seconds
        return t[keep], self.arrival[order][keep], self.values[order][keep]


def _executor(context, fallback):
    """
    Return rclpy's events executor where it has one, else `fallback`.

    The events executor dispatches from a queue filled in C++: for the 2,000 messages a
    second of a 1 kHz stream it takes a fraction of the CPU the single-threaded executor
    spends building a wait set per callback.
    """
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        return fallback(context=context)
    return EventsExecutor(context=context)


class LiveClient:
    """
    A client of the node named `node` (``/orient_traj``) in a ROS context of its own.

    Parameters
    ----------
    node : str
        The node's fully qualified name; its topics are ``NODE/pose``, ``NODE/twist``,
        ``NODE/goal`` and its services ``NODE/start``, ``NODE/stop``,
        ``NODE/set_parameters``, ``NODE/get_parameters``.

    """

    def __init__(self, node='/orient_traj'):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped, TwistStamped
        from rcl_interfaces.srv import GetParameters, SetParameters
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_srvs.srv import Trigger

        self.node_name = node.rstrip('/') or '/orient_traj'
        self._rclpy = rclpy
        self._context = rclpy.Context()
        rclpy.init(context=self._context, args=[])
        self._node = rclpy.create_node('orient_traj_gui', context=self._context,
                                       start_parameter_services=False)
        self._executor = _executor(self._context, SingleThreadedExecutor)
        self._executor.add_node(self._node)
        self._lock = threading.Lock()
        self._poses = _Ring(MAX_KEPT, 4)
        self._twists = _Ring(MAX_KEPT, 3)
        self._frame = None
        self.diagnostics = None
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        name = self.node_name
        self._pose_topic = f'{name}/pose'
        self._node.create_subscription(PoseStamped, self._pose_topic, self._pose, qos,
                                       raw=True)
        self._node.create_subscription(TwistStamped, f'{name}/twist', self._twist, qos,
                                       raw=True)
        self._node.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostics, 10)
        self._goal = self._node.create_publisher(PoseStamped, f'{name}/goal', 10)
        self._start = self._node.create_client(Trigger, f'{name}/start')
        self._stop = self._node.create_client(Trigger, f'{name}/stop')
        self._set = self._node.create_client(SetParameters, f'{name}/set_parameters')
        self._get = self._node.create_client(GetParameters, f'{name}/get_parameters')
        self._types = {'Trigger': Trigger, 'SetParameters': SetParameters,
                       'GetParameters': GetParameters, 'PoseStamped': PoseStamped}
        self._closed = False
        self._thread = threading.Thread(target=self._spin, name='gui-ros', daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._closed and self._context.ok():
            try:
                self._executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: B902 - a shutdown while spinning ends the thread
                if self._closed:
                    return
                raise

    # What comes in.

    @property
    def received(self):
        """Count the poses received so far."""
        return self._poses.count

    def _pose(self, data):
        # Pose: position (3 doubles), then orientation x, y, z, w.
        stamp, at = _stamp_and_offset(data, 24)
        (length,) = struct.unpack_from('<I', data, 12)
        with self._lock:
            self._poses.add(stamp, struct.unpack_from('<4d', data, at))
            self._frame = data[16:16 + length - 1]

    @property
    def frame_id(self):
        """Return the frame of the last pose received (None before any)."""
        frame = self._frame
        return None if frame is None else bytes(frame).decode('utf-8', 'replace')

    def _twist(self, data):
        # Twist: linear (3 doubles), then angular.
        stamp, at = _stamp_and_offset(data, 24)
        with self._lock:
            self._twists.add(stamp, struct.unpack_from('<3d', data, at))

    def _diagnostics(self, msg):
        for status in msg.status:
            if status.hardware_id == self.node_name:
                levels = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
                level = status.level if isinstance(status.level, int) else \
                    int.from_bytes(status.level, 'little')
                with self._lock:
                    self.diagnostics = {
                        'level': levels.get(level, str(level)), 'message': status.message,
                        'values': {kv.key: kv.value for kv in status.values},
                        'at': time.time()}

    def snapshot(self, seconds):
        """
        Return the samples of the last `seconds` (by stamp) received.

        Returns
        -------
        dict
            ``t`` (stamps, s), ``arrival`` (wall time received, s), ``quaternions``
            (N, 4), ``omega_t``, ``omega`` (M, 3), ``received`` (all so far),
            ``diagnostics`` (the node's last status, or None) and ``connected`` (the node's
            stream has a publisher).

        """
        with self._lock:
            t, arrival, q = self._poses.last(seconds)
            wt, _, w = self._twists.last(seconds)
            received, diagnostics = self._poses.count, self.diagnostics
        return {'t': t, 'arrival': arrival, 'quaternions': q, 'omega_t': wt, 'omega': w,
                'received': received, 'diagnostics': diagnostics,
                'connected': self.connected()}

    def connected(self):
        """Tell whether the node is there (its stream has a publisher)."""
        return self._node.count_publishers(self._pose_topic) > 0

    # What goes out.

    def _call(self, client, request, read):
        answer = Answer()
        if not client.wait_for_service(timeout_sec=SERVICE_WAIT_S):
            answer.give(False, f'{client.srv_name} is not offered: is the node running?')
            return answer

        def done(future):
            try:
                answer.give(*read(future.result()))
            except Exception as err:  # noqa: B902 - the answer says what went wrong
                answer.give(False, f'{type(err).__name__}: {err}')

        client.call_async(request).add_done_callback(done)
        return answer

    def start(self):
        """Call ``~/start``; return its :class:`Answer`."""
        return self._call(self._start, self._types['Trigger'].Request(),
                          lambda r: (r.success, r.message))

    def stop(self):
        """Call ``~/stop``; return its :class:`Answer`."""
        return self._call(self._stop, self._types['Trigger'].Request(),
                          lambda r: (r.success, r.message))

    def set_parameters(self, values):
        """
        Set the node's parameters `values` (name → bool, float, str) at once.

        Returns
        -------
        Answer
            ok with ``set``, or not with the node's reason for each one it refused.

        """
        from rclpy.parameter import Parameter
        request = self._types['SetParameters'].Request()
        request.parameters = [Parameter(k, value=v).to_parameter_msg()
                              for k, v in values.items()]

        def read(response):
            refused = [r.reason for r in response.results if not r.successful]
            return (not refused, '; '.join(dict.fromkeys(refused)) if refused else 'set')

        return self._call(self._set, request, read)

    def get_frame_id(self):
        """Return the node's ``frame_id`` parameter (None if it does not answer)."""
        request = self._types['GetParameters'].Request()
        request.names = ['frame_id']
        answer = self._call(self._get, request,
                            lambda r: (bool(r.values), r.values[0].string_value
                                       if r.values else 'no value'))
        ok, value = answer.wait(SERVICE_WAIT_S + 1)
        return value if ok else None

    def send_goal(self, q):
        """
        Publish the goal `q` (x, y, z, w) on ``~/goal`` in the frame the node streams in.

        Returns
        -------
        str
            The frame used; None if the node is not there (nothing sent).

        """
        frame = self.frame_id or self.get_frame_id()
        if frame is None or self._goal.get_subscription_count() == 0:
            return None
        msg = self._types['PoseStamped']()
        msg.header.frame_id = frame
        msg.header.stamp = self._node.get_clock().now().to_msg()
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in q)
        self._goal.publish(msg)
        return frame

    def close(self):
        """End the spinning thread and the context."""
        self._closed = True
        self._thread.join(timeout=2.0)
        try:
            self._executor.shutdown(timeout_sec=0.5)
            self._node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self._context)
