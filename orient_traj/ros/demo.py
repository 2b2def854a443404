"""
The node side of ``orient-traj demo``: the node started, driven, recorded and replayed.

:func:`record` starts the node as a robot stack would (``orient_traj_node --params-file
config/default.yaml`` with recording on), streams the paper's Table 1 case once per method
through the node's parameters and ``~/start``, and replays one recorded bag into a
subscriber. The sub-command (:mod:`orient_traj.cli.demo`) reads the bags back.
"""
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

NODE = '/orient_traj'
DURATION = 2.0
RATE = 50.0


def config_file():
    """Return the path of config/default.yaml (source tree or installed share/)."""
    here = Path(__file__).resolve().parents[2] / 'config' / 'default.yaml'
    if here.exists():
        return here
    return Path(sys.prefix) / 'share' / 'orient_traj' / 'config' / 'default.yaml'


def _node_command():
    script = Path(sys.executable).parent / 'orient_traj_node'
    if script.exists():
        return [str(script)]
    return [sys.executable, '-m', 'orient_traj.ros.main']


class _Driver:
    """A client of the node: sets its parameters, starts runs, counts what arrives."""

    def __init__(self):
        import rclpy
        from geometry_msgs.msg import QuaternionStamped
        from rcl_interfaces.srv import SetParameters
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_srvs.srv import Trigger
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('orient_traj_demo', context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.set_client = self.node.create_client(SetParameters, f'{NODE}/set_parameters')
        self.start_client = self.node.create_client(Trigger, f'{NODE}/start')
        self.received = {}
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for topic in (f'{NODE}/orientation', '/demo/replayed/orientation'):
            self.received[topic] = []
            self.node.create_subscription(
                QuaternionStamped, topic,
                lambda msg, topic=topic: self.received[topic].append(msg), qos)
        self.trigger = Trigger

    def spin_until(self, done, timeout, what):
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                raise RuntimeError(f'timed out after {timeout:g} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.02)

    def call(self, client, request, what):
        self.spin_until(lambda: client.service_is_ready(), 20.0, f'{what} to be offered')
        future = client.call_async(request)
        self.spin_until(future.done, 10.0, what)
        return future.result()

    def set_parameters(self, values):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        request = SetParameters.Request()
        request.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        for result in self.call(self.set_client, request, 'set_parameters').results:
            if not result.successful:
                raise RuntimeError(f'the node refused the parameters: {result.reason}')

    def run(self, count):
        topic = f'{NODE}/orientation'
        self.spin_until(lambda: self.node.count_publishers(topic) > 0, 20.0,
                        'the node to publish')
        self.received[topic].clear()
        answer = self.call(self.start_client, self.trigger.Request(), '~/start')
        if not answer.success:
            raise RuntimeError(f'~/start failed: {answer.message}')
        self.spin_until(lambda: len(self.received[topic]) >= count, DURATION * 3 + 10,
                        f'{count} samples')
        return list(self.received[topic])

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def _wait_for_bag(record_dir, known, timeout=10.0):
    """Return the run directory that appeared in ``record_dir`` with its metadata.yaml."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        new = [p for p in sorted(record_dir.iterdir()) if p not in known and p.is_dir()]
        if new and (new[-1] / 'metadata.yaml').exists():
            return new[-1]
        time.sleep(0.05)
    raise RuntimeError(f'no finished bag appeared in {record_dir} within {timeout:g} s')


def _start_node(record_dir, log_path):
    # The node and this process's client alike stay on this machine unless told otherwise.
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    command = _node_command() + [
        '--ros-args', '--params-file', str(config_file()), '-p', f'record_dir:={record_dir}',
        '-p', f'duration:={DURATION}', '-p', f'rate:={RATE}', '-p', 'mode:=once']
    log = open(log_path, 'w', encoding='utf-8')
    return subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT), log


def _stop_node(process):
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.returncode


def record(output, progress):
    """
    Record the Table 1 case once per method with the node, then replay the slerp bag.

    Parameters
    ----------
    output : str or Path
        The node's recordings go to ``output/bags``, its log to ``output/node.log``.
    progress : callable
        Called with one line as each step is done.

    Returns
    -------
    dict
        ``bags`` (method → bag directory), ``replay`` (the replay's report) and
        ``defaults`` (config/default.yaml's node parameters).

    Raises
    ------
    RuntimeError
        The node did not answer, stream or record in time, refused, or did not exit cleanly.
    OSError
        ``output`` cannot be written.

    """
    import orient_traj as ot
    from orient_traj.ros import replay

    output = Path(output)
    record_dir = output / 'bags'
    record_dir.mkdir(parents=True, exist_ok=True)
    params = read_defaults()
    count = round(DURATION * RATE) + 1
    progress(f'starting orient_traj_node (Table 1: {params["start"]} -> {params["goal"]}, '
             f'{DURATION:g} s at {RATE:g} Hz, recording to {record_dir})')
    process, log = _start_node(record_dir, output / 'node.log')
    driver = _Driver()
    bags = {}
    try:
        for i, method in enumerate(ot.METHODS, 1):
            known = set(record_dir.iterdir())
            driver.set_parameters({'method': method})
            samples = driver.run(count)
            bags[method] = _wait_for_bag(record_dir, known)
            last = samples[-1].quaternion
            progress(f'[{i}/{len(ot.METHODS)}] {method}: {len(samples)} samples streamed, '
                     f'last ({last.x:.4f}, {last.y:.4f}, {last.z:.4f}, {last.w:.4f}), '
                     f'recorded to {bags[method].name}')
        replayed_topic = '/demo/replayed/orientation'
        progress(f'replaying the slerp bag onto {replayed_topic}')
        result = replay.replay(str(bags['slerp']), topics=[f'{NODE}/orientation'],
                               remap={f'{NODE}/orientation': replayed_topic}, wait=5.0)
        driver.spin_until(lambda: len(driver.received[replayed_topic]) >= count, 10.0,
                          'the replayed samples')
        replay_line = result.report()
        progress(replay_line.replace('\n', '; '))
    finally:
        driver.close()
        status = _stop_node(process)
        log.close()
    if status != 0:
        raise RuntimeError(f'the node exited with status {status}; see {output / "node.log"}')
    return {'bags': bags, 'replay': replay_line, 'defaults': params}


def read_defaults():
    """Return the node's parameters in config/default.yaml (the demo's case)."""
    import yaml
    with open(config_file(), encoding='utf-8') as f:
        return yaml.safe_load(f)['orient_traj']['ros__parameters']
