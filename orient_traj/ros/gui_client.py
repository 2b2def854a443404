"""
The GUI's client of a running node: its stream and diagnostics in; goals, runs, parameters out.

:class:`LiveClient` spins a node of its own (``orient_traj_gui``) in a context of its own on a
thread of its own, so that the page never waits on ROS: callbacks only append to bounded
buffers, which the page reads (:meth:`LiveClient.snapshot`) at its own pace. Commands return
at once with a future-like :class:`Answer` that the page may wait on with a timeout.
"""
import collections
import threading
import time

import numpy as np

# The most samples kept (the last seconds of a 1 kHz stream) and diagnostics statuses kept.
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
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._lock = threading.Lock()
        self._stamps = collections.deque(maxlen=MAX_KEPT)
        self._arrivals = collections.deque(maxlen=MAX_KEPT)
        self._quaternions = collections.deque(maxlen=MAX_KEPT)
        self._omega = collections.deque(maxlen=MAX_KEPT)
        self._omega_stamps = collections.deque(maxlen=MAX_KEPT)
        self.received = 0
        self.frame_id = None
        self.diagnostics = None
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        name = self.node_name
        self._pose_topic = f'{name}/pose'
        self._node.create_subscription(PoseStamped, self._pose_topic, self._pose, qos)
        self._node.create_subscription(TwistStamped, f'{name}/twist', self._twist, qos)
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

    def _pose(self, msg):
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        o = msg.pose.orientation
        with self._lock:
            self._stamps.append(stamp)
            self._arrivals.append(time.time())
            self._quaternions.append((o.x, o.y, o.z, o.w))
            self.received += 1
            self.frame_id = msg.header.frame_id

    def _twist(self, msg):
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        w = msg.twist.angular
        with self._lock:
            self._omega_stamps.append(stamp)
            self._omega.append((w.x, w.y, w.z))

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
            t = np.array(self._stamps, dtype=float)
            arrival = np.array(self._arrivals, dtype=float)
            q = np.array(self._quaternions, dtype=float).reshape(-1, 4)
            wt = np.array(self._omega_stamps, dtype=float)
            w = np.array(self._omega, dtype=float).reshape(-1, 3)
            received, diagnostics = self.received, self.diagnostics
        if len(t):
            keep = t >= t[-1] - seconds
            t, arrival, q = t[keep], arrival[keep], q[keep]
        if len(wt):
            keep = wt >= wt[-1] - seconds
            wt, w = wt[keep], w[keep]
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
