"""
The ~/plan service, answered from a process of its own so that it never stalls the stream.

rclpy converts a service response to C while holding Python's global lock: about 7 ms
for 1,000 poses and 50 ms for 10,000, during which the node's streaming thread could not
publish. So the node starts `PlanServer`, a child process with a small node of its own
(``<node name>_plan``) that offers the service under the node's resolved ``~/plan`` name
and gets every accepted parameter set through a pipe. The child ends when the pipe closes:
when the node is destroyed, and also when the node's process dies however it dies. It runs
at ordinary scheduling even when the node runs at a real-time policy.

"""
import math
import multiprocessing
import threading
import time

from nav_msgs.msg import Path
from nav_msgs.srv import GetPlan
import numpy as np
import orient_traj as ot
from orient_traj.errors import fail
from orient_traj.ros import ending, messages, parameters, realtime
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Header

# How long a parameter change waits for the child to take it, s.
UPDATE_TIMEOUT_S = 2.0
# Most poses one answer holds: rclpy sends only Python messages, about 1.2 kB a pose in this
# process while the answer is built and sent (2.4 GB for a run of ot.MAX_SAMPLES samples,
# which the node streams from arrays of 80 B a sample).
MAX_POSES = 200_000


def _check_request(request):
    """Refuse what the request itself holds: its frame ids, its tolerance."""
    for name, header in (('start', request.start.header), ('goal', request.goal.header)):
        reason = parameters.frame_rule(f'{name}.header.frame_id', header.frame_id)
        if reason:
            raise ot.OrientationError(reason)
    if not (math.isfinite(request.tolerance) and request.tolerance >= 0.0):
        fail('tolerance', 'must be a finite number >= 0 (a plan ends at its goal exactly)',
             repr(request.tolerance))


def answer(values, request, now_ns, logger):
    """
    Answer one GetPlan request with the parameters `values`.

    An all-zero quaternion in the request's start or goal stands for that parameter (with
    the position it gives); otherwise the request's pose is used. Positions go linearly in
    time from start to goal. A refused request is logged and answered with an empty Path.

    Parameters
    ----------
    values : dict
        Every parameter of `parameters.NAMES` by name.
    request : nav_msgs.srv.GetPlan.Request
        The request.
    now_ns : int
        The time of the answer (the first pose's stamp), ns.
    logger : rclpy logger
        Where refusals and the core's notes go.

    Returns
    -------
    nav_msgs.msg.Path

    """
    frame_id = values['frame_id']
    try:
        _check_request(request)
        samples = round(values['duration'] * values['rate']) + 1
        if samples > MAX_POSES:
            fail('~/plan', f'answers at most {MAX_POSES} poses (the stream takes up to '
                 f'{ot.MAX_SAMPLES} samples)', f'{values["duration"]:g} s × '
                 f'{values["rate"]:g} Hz = {samples} samples')
    except ot.OrientationError as err:
        logger.error(f'~/plan refused: {err}')
        return Path(header=Header(stamp=messages.stamp(now_ns), frame_id=frame_id))
    ends = []
    for pose in (request.start.pose, request.goal.pose):
        q = pose.orientation
        given = np.array([q.x, q.y, q.z, q.w])
        position = pose.position
        ends.append((given, np.array([position.x, position.y, position.z]))
                    if given.any() else (None, None))
    try:
        for name, (_, position) in zip(('start', 'goal'), ends):
            if position is not None and not np.isfinite(position).all():
                fail(name, 'position must be finite', _triple(position))
        traj, notes = parameters.plan(values, start=ends[0][0], goal=ends[1][0])
        if len(traj) > MAX_POSES:
            # A least-time plan (duration 0) is only counted once it is planned.
            fail('~/plan', f'answers at most {MAX_POSES} poses (the stream takes up to '
                 f'{ot.MAX_SAMPLES} samples)', f'the least time {traj.duration:g} s × '
                 f'{values["rate"]:g} Hz = {len(traj)} samples')
        positions = traj.positions
        if ends[0][0] is not None or ends[1][0] is not None:
            first = positions[0] if ends[0][1] is None else ends[0][1]
            last = positions[-1] if ends[1][1] is None else ends[1][1]
            with np.errstate(over='ignore'):
                step = last - first
            if not np.isfinite(step).all():
                fail('goal', 'position must be a finite distance from the start',
                     f'{_triple(last)} from {_triple(first)}')
            share = traj.t / traj.t[-1] if traj.t[-1] > 0 else np.zeros_like(traj.t)
            positions = first + np.outer(share, step)
    except ot.OrientationError as err:
        logger.error(f'~/plan refused: {err}')
        return Path(header=Header(stamp=messages.stamp(now_ns), frame_id=frame_id))
    for note in notes:
        logger.warning(note)
    stamps = messages.Schedule(now_ns, values['rate']).stamp(
        np.arange(len(traj.t), dtype=np.int64))
    return messages.path(frame_id, now_ns, stamps, positions, traj.quaternions)


def _triple(position):
    return '(' + ', '.join(f'{x:g}' for x in position) + ')'


class PlanServer:
    """
    The child process that answers ~/plan; its parent sends it each accepted parameter set.

    Parameters
    ----------
    service_name : str
        The node's resolved ``~/plan`` name (namespace and remapping applied).
    node_name : str
        The node's name; the child's node is ``<node_name>_plan`` in the same namespace.
    namespace : str
        The node's namespace.
    values : dict
        The parameters to plan with until `update` says otherwise.
    use_sim_time : bool
        Stamp answers with the simulated clock, as the node does.

    """

    def __init__(self, service_name, node_name, namespace, values, use_sim_time):
        context = multiprocessing.get_context('spawn')
        self._conn, child = context.Pipe()
        self._process = context.Process(
            target=_serve, args=(child, dict(values), service_name, f'{node_name}_plan',
                                 namespace, use_sim_time), name='orient_traj ~/plan', daemon=True)
        self._process.start()
        child.close()
        self._lock = threading.Lock()
        self._sent = 0
        self._ready = False

    def wait_ready(self, timeout):
        """
        Wait until the child offers the service, at most `timeout` s; return whether it does.

        The node says it is ready only after this, so that ~/plan answers from then on,
        and its first run does not share the start-up of the child's middleware.

        """
        with self._lock:
            deadline = time.monotonic() + timeout
            try:
                while not self._ready and self._conn.poll(max(0.0, deadline - time.monotonic())):
                    self._take(self._conn.recv())
            except (EOFError, OSError):
                pass
            return self._ready

    def is_alive(self):
        """Return whether the child process is still running."""
        return self._process.is_alive()

    def _take(self, number):
        # 0 is the child's "ready"; other numbers acknowledge parameter sets.
        if number == 0:
            self._ready = True

    def update(self, values):
        """
        Plan with `values` from now on.

        Returns once the child has them (so a ~/plan call after a parameter set answers
        with the new set), or after `UPDATE_TIMEOUT_S` if the child is still starting; a
        child that is gone is not an error here.

        """
        with self._lock:
            self._sent += 1
            deadline = time.monotonic() + UPDATE_TIMEOUT_S
            try:
                self._conn.send((self._sent, dict(values)))
                # Acknowledgements of earlier sets that timed out may come first.
                while self._conn.poll(max(0.0, deadline - time.monotonic())):
                    number = self._conn.recv()
                    self._take(number)
                    if number == self._sent:
                        break
            except (EOFError, OSError):
                pass

    def close(self, timeout=2.0):
        """End the child now (it may still be starting), and kill it if it lingers."""
        with self._lock:
            self._conn.close()
        self._process.terminate()
        self._process.join(timeout)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()


def _serve(conn, values, service_name, node_name, namespace, use_sim_time):
    """Run in the child: offer the service until the pipe closes or a signal ends it."""
    # A node started under a real-time policy passes it on; answers must not compete
    # with the stream (see realtime). Before rclpy.init, so the middleware's threads
    # are made at ordinary scheduling too.
    realtime.normal_scheduling()
    rclpy.init(args=[])
    # The service and /rosout (its refusals are logged there) only: no parameter services,
    # so that the helper adds little to the domain's discovery.
    node = rclpy.create_node(node_name, namespace=namespace, parameter_overrides=[
        Parameter('use_sim_time', value=use_sim_time)], start_parameter_services=False)
    current = {'values': values}

    def callback(request, response):
        response.plan = answer(current['values'], request,
                               node.get_clock().now().nanoseconds, node.get_logger())
        return response

    def listen():
        try:
            while True:
                number, current['values'] = conn.recv()
                conn.send(number)
        except (EOFError, OSError):
            pass
        executor.shutdown(timeout_sec=0)

    executor = SingleThreadedExecutor()
    node.create_service(GetPlan, service_name, callback)
    executor.add_node(node)
    conn.send(0)  # ready: the service is offered (sent before listen() may send too)
    threading.Thread(target=listen, daemon=True).start()
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    # As the node's process ends (see ending); an error above is multiprocessing's to report.
    ending.end(0)
