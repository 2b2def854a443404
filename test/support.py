"""Helpers shared by several test modules: a batch of CLI runs, a bag recorded by the node."""
import contextlib
import json
import math
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

from orient_traj.follow import PROCESS_NAME

NODE = str(pathlib.Path(sys.executable).parent / 'orient_traj_node')

_BATCH = """
import contextlib, io, json, sys, traceback, warnings
from orient_traj.cli import main
results = []
for argv in json.load(sys.stdin):
    out, err = io.StringIO(), io.StringIO()
    # catch_warnings: each case starts from the interpreter's filters, as a fresh process.
    with warnings.catch_warnings(), contextlib.redirect_stdout(out), \\
            contextlib.redirect_stderr(err):
        try:
            status = main(argv)
        except SystemExit as exit_:
            status = exit_.code if isinstance(exit_.code, int) else 1
        except BaseException:
            traceback.print_exc()
            status = 1
    results.append([status, out.getvalue(), err.getvalue()])
print(json.dumps(results))
"""


def run_cli_batch(argvs, timeout=120):
    """
    Run `orient_traj.cli.main` on each argument list in one child process.

    Returns
    -------
    list of (int, str, str)
        Exit status, stdout and stderr of each run, in order.

    """
    done = subprocess.run([sys.executable, '-c', _BATCH], input=json.dumps(argvs),
                          capture_output=True, text=True, timeout=timeout,
                          env=os.environ.copy())
    assert done.returncode == 0, done.stderr
    return [tuple(result) for result in json.loads(done.stdout)]


def record_with_node(record_dir, duration, rate):
    """
    Record one run of the node as a user starts it; return the bag directory.

    The node runs as a subprocess with ``autostart`` and ``record_dir``, and is stopped by
    SIGINT once the run's bag is finished.

    """
    node = subprocess.Popen(
        [NODE, '--ros-args', '-p', 'autostart:=true', '-p', f'record_dir:={record_dir}',
         '-p', f'duration:={duration}', '-p', f'rate:={rate}', '-p', 'mode:=once'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=os.environ.copy())
    try:
        deadline = time.monotonic() + 20
        while not list(pathlib.Path(record_dir).glob('*/metadata.yaml')):
            assert time.monotonic() < deadline and node.poll() is None, 'no bag was finished'
            time.sleep(0.05)
    finally:
        node.send_signal(signal.SIGINT)
        log = node.communicate(timeout=10)[0]
    assert node.returncode == 0, log
    (bag,) = pathlib.Path(record_dir).glob('*/metadata.yaml')
    return bag.parent


def wait(condition, what, timeout=20.0, poll=0.01):
    """Poll `condition` until it holds; fail the test after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(poll)


def _spawned(pid, planner):
    """
    Return the pid of the node process `pid`'s planner of goals, or of its ~/plan helper.

    The planner names itself as it starts (the node is ready only once it has); until it
    has, the two are told apart by waiting for it.
    """
    found = {}

    def named():
        found.update({True: [], False: []})
        for task in os.listdir(f'/proc/{pid}/task'):
            with open(f'/proc/{pid}/task/{task}/children') as listed:
                for child in listed.read().split():
                    with open(f'/proc/{child}/cmdline', 'rb') as cmdline:
                        if b'spawn_main' not in cmdline.read():
                            continue
                    with open(f'/proc/{child}/comm', 'rb') as comm:
                        found[comm.read().strip() == PROCESS_NAME.encode()].append(int(child))
        return len(found[True]) == 1

    wait(named, f'node {pid} to have one planner of goals that has named itself', poll=0.05)
    what = 'planners of goals' if planner else '~/plan helpers'
    assert len(found[planner]) == 1, f'node {pid} has {len(found[planner])} {what}'
    return found[planner][0]


def plan_helper(pid):
    """Return the pid of the ~/plan helper process of the node process `pid`."""
    return _spawned(pid, planner=False)


def goal_planner(pid):
    """Return the pid of the planner process of goals of the node process `pid`."""
    return _spawned(pid, planner=True)


def waiting_in(pid, depth=0):
    """
    Describe where process `pid` and its children wait: each thread's name, kernel wait.

    For the message of a test whose process did not end in time.
    """
    lines = []
    try:
        tasks = sorted(os.listdir(f'/proc/{pid}/task'), key=int)
    except OSError:
        return [f'{"  " * depth}process {pid}: gone']
    lines.append(f'{"  " * depth}process {pid}:')
    children = []
    for task in tasks:
        try:
            base = f'/proc/{pid}/task/{task}'
            with open(f'{base}/comm') as name, open(f'{base}/wchan') as channel, \
                    open(f'{base}/children') as listed:
                lines.append(f'{"  " * depth}  {name.read().strip()} ({task}) in '
                             f'{channel.read() or "-"}')
                children += listed.read().split()
        except OSError:
            continue
    for child in children:
        lines += waiting_in(int(child), depth + 1)
    return lines


def fifo_allowed(priority):
    """Return whether ``chrt -f PRIORITY`` can start a process here (root or CAP_SYS_NICE)."""
    chrt = shutil.which('chrt')
    return chrt is not None and subprocess.run(
        [chrt, '-f', str(priority), 'true'], capture_output=True).returncode == 0


@contextlib.contextmanager
def rclpy_session(make):
    """Initialise rclpy, yield ``make()`` (anything with ``close``); close it and shut down."""
    import rclpy
    rclpy.init()
    made = make()
    try:
        yield made
    finally:
        made.close()
        rclpy.try_shutdown()


@contextlib.contextmanager
def spun_client(name):
    """
    Initialise rclpy and yield a node of `name` spun in the background; shut all down after.

    Nothing may spin a node being destroyed (a crash, not an error: ros2/rclpy#663), so the
    spinner stops first.

    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from orient_traj.ros.spinning import Spinner
    rclpy.init()
    node = rclpy.create_node(name)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = Spinner(executor)
    try:
        yield node
    finally:
        spinner.stop()
        node.destroy_node()
        rclpy.try_shutdown()


def parameter_request():
    """Return a GetPlan request whose all-zero start and goal stand for the parameters."""
    from nav_msgs.srv import GetPlan

    request = GetPlan.Request()
    request.start.pose.orientation.w = request.goal.pose.orientation.w = 0.0
    return request


def ruckig_motion(distance, velocity=math.inf, acceleration=math.inf, jerk=math.inf):
    """Return ruckig's time-optimal rest-to-rest motion over `distance` in one dimension."""
    import ruckig
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [distance]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [velocity], [acceleration], [jerk]
    motion = ruckig.Trajectory(1)
    assert ruckig.Ruckig(1).calculate(inp, motion) == ruckig.Result.Working
    return motion


def call_service(client, srv_type, name, request, timeout=20.0, tries=1):
    """
    Call service `name` of type `srv_type` from node `client` (spun elsewhere); the answer.

    `tries` > 1 asks again, each within its share of `timeout`: only where asking twice
    changes nothing (the first request to a new process can be lost).
    """
    service = client.create_client(srv_type, name)
    try:
        wait(service.service_is_ready, name, timeout)
        for _ in range(tries):
            future = service.call_async(request)
            deadline = time.monotonic() + timeout / tries
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            if future.done():
                return future.result()
        raise AssertionError(f'timed out waiting for the answer of {name}')
    finally:
        client.destroy_client(service)


class InProcess:
    """
    A node spun in this process, and a client node that keeps one of its topics raw.

    Parameters
    ----------
    node : rclpy.node.Node
        The node under test, spun by a multi-threaded executor of 3 threads.
    client_name : str
        The client node's name; it has its own single-threaded executor.
    msg_type, topic, qos :
        The topic whose serialized messages go to `raw` (under `lock`).
    namespace : str
        The node's namespace: `call` names services below ``<namespace>/orient_traj/``.
    extra : sequence of tuple
        More ``create_subscription`` arguments for the client, made before spinning.
    timeout : float
        How long discovery and each service call may take, s.

    """

    def __init__(self, node, client_name, msg_type, topic, qos, namespace, extra=(),
                 timeout=20.0):
        import threading

        import rclpy
        from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

        from orient_traj.ros.spinning import Spinner
        self.node = node
        self.namespace = namespace
        self.timeout = timeout
        self.client = rclpy.create_node(client_name)
        self.raw = []
        self.lock = threading.Lock()
        self.subscription = self.client.create_subscription(msg_type, topic, self._keep, qos,
                                                            raw=True)
        for args in extra:
            self.client.create_subscription(*args)
        executors = [MultiThreadedExecutor(num_threads=3), SingleThreadedExecutor()]
        executors[0].add_node(self.node)
        executors[1].add_node(self.client)
        self.spinners = [Spinner(e) for e in executors]
        wait(lambda: self.subscription.get_publisher_count() > 0, 'discovery', timeout)

    def _keep(self, data):
        with self.lock:
            self.raw.append(data)

    def call(self, srv_type, name, request):
        """Call the node's service `name`; return the answer."""
        return call_service(self.client, srv_type, f'{self.namespace}/orient_traj/{name}',
                            request, self.timeout)

    def close(self):
        """Stop the spinning, then destroy both nodes."""
        # Nothing may spin a node being destroyed (a crash, not an error: ros2/rclpy#663).
        for spinner in self.spinners:
            spinner.stop()
        self.node.destroy_node()
        self.client.destroy_node()
