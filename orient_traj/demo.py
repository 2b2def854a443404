"""
``orient-traj demo``: the main job on the paper's defaults, end to end, with progress.

It starts the node as a robot stack would (``orient_traj_node --params-file
config/default.yaml`` with recording on), streams the paper's Table 1 case once per
method through the node's parameters and ``~/start``, reads every recorded bag back,
replays one into a subscriber, and writes the figures and the comparison table.
"""
import argparse
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

NODE = '/orient_traj'
DURATION = 2.0
RATE = 50.0


def _progress(message):
    print(f'demo: {message}', file=sys.stderr, flush=True)


def config_file():
    """Return the path of config/default.yaml (source tree or installed share/)."""
    here = Path(__file__).resolve().parent.parent / 'config' / 'default.yaml'
    if here.exists():
        return here
    return Path(sys.prefix) / 'share' / 'orient_traj' / 'config' / 'default.yaml'


def _node_command():
    script = Path(sys.executable).parent / 'orient_traj_node'
    if script.exists():
        return [str(script)]
    return [sys.executable, '-m', 'orient_traj.ros.node']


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


def run(output):
    """Run the whole demo into ``output``; return a dict of what it made."""
    import orient_traj as ot
    from orient_traj import report
    from orient_traj.bag.info import info
    from orient_traj.ros import replay

    output = Path(output)
    record_dir = output / 'bags'
    record_dir.mkdir(parents=True, exist_ok=True)
    params = _read_defaults()
    count = round(DURATION * RATE) + 1
    _progress(f'starting orient_traj_node (Table 1: {params["start"]} -> {params["goal"]}, '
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
            _progress(f'[{i}/{len(ot.METHODS)}] {method}: {len(samples)} samples streamed, '
                      f'last ({last.x:.4f}, {last.y:.4f}, {last.z:.4f}, {last.w:.4f}), '
                      f'recorded to {bags[method].name}')
        replayed_topic = '/demo/replayed/orientation'
        _progress(f'replaying the slerp bag onto {replayed_topic}')
        result = replay.replay(str(bags['slerp']), topics=[f'{NODE}/orientation'],
                               remap={f'{NODE}/orientation': replayed_topic}, wait=5.0)
        driver.spin_until(lambda: len(driver.received[replayed_topic]) >= count, 10.0,
                          'the replayed samples')
        replay_line = result.report()
        _progress(replay_line.replace('\n', '; '))
    finally:
        driver.close()
        status = _stop_node(process)
        log.close()
    if status != 0:
        raise RuntimeError(f'the node exited with status {status}; see {output / "node.log"}')

    (output / 'info').mkdir(exist_ok=True)
    figures = {}
    for method, bag in bags.items():
        text = info(str(bag))
        (output / 'info' / f'{method}.txt').write_text(text + '\n', encoding='utf-8')
        figures[method] = report.plot_series(report.load_series(str(bag)),
                                             str(output / 'figures' / method))
        _progress(f'read back {bag.name}: {len(figures[method])} figures')
    _progress('comparing every method on Table 1')
    table = report.compare_case(params['start'], params['goal'], output / 'compare',
                                duration=DURATION, rate=RATE)
    return {'bags': bags, 'figures': figures, 'compare': table, 'replay': replay_line,
            'output': output}


def _read_defaults():
    import yaml
    with open(config_file(), encoding='utf-8') as f:
        return yaml.safe_load(f)['orient_traj']['ros__parameters']


def main(argv=None):
    """Run ``orient-traj demo [-o DIR]``; return the exit status."""
    parser = argparse.ArgumentParser(prog='orient-traj demo', description=__doc__.split('\n')[0])
    parser.add_argument('-o', '--output', default='demo_out', metavar='DIR',
                        help='where to write bags, figures and tables (default demo_out)')
    args = parser.parse_args(argv)
    began = time.monotonic()
    try:
        made = run(args.output)
    except (RuntimeError, OSError) as err:
        print(f'orient-traj demo: error: {err}', file=sys.stderr)
        return 1
    out = made['output']
    print(f'\norient-traj demo: done in {time.monotonic() - began:.1f} s. Everything is in '
          f'{out}/:')
    print(f'  bags/        {len(made["bags"])} recorded runs (orient-traj info / replay / plot)')
    print('  info/        what `orient-traj info` says of each bag')
    print("  figures/     the paper's figures from each recording (sphere trace, V, ω, α)")
    print('  compare/     every method side by side + metrics.md / metrics.csv')
    print(f"  node.log     the node's log\n\nreplay: {made['replay']}\n")
    print((out / 'compare' / 'metrics.md').read_text(encoding='utf-8')
          if (out / 'compare' / 'metrics.md').exists() else '')
    return 0
