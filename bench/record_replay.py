"""Benchmark recording in the node (extra CPU, loss at 1 kHz) and the replay of its bag."""
# 1. orient_traj_node streams 10 s at 1 kHz on ~/pose, ~/orientation and ~/twist to a
#    subscriber in this process, without and then with record_dir: the node's CPU (share of
#    one core, from /proc), samples lost, arrival intervals, and the bag it wrote.
# 2. `orient-traj replay BAG --report` republishes that bag into a subscriber in this
#    process: messages received, and the replay's lateness p50/p99/max vs the recording.
#     .venv/bin/python bench/record_replay.py [--rate 1000] [--duration 10] [--rounds 2]
import argparse
import contextlib
import glob
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from bench import stream  # noqa: E402,I100  (sets the ROS environment before rclpy is imported)

from orient_traj.ros.spinning import Spinner  # noqa: E402,I100,I202
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

CLI = os.path.join(os.path.dirname(sys.executable), 'orient-traj')


def node_run(rate, duration, record_dir, during=contextlib.nullcontext, depth=10, prefix=()):
    """
    Stream one run from a fresh node process; return its figures and the node's log.

    ``during(process)`` gives a context manager entered around the streaming (e.g. a
    load on the node); `depth` is the subscriptions' queue depth; `prefix` goes before
    the node's command (e.g. ``('chrt', '-f', '50')``).

    """
    ros_args = ['-p', f'rate:={rate}', '-p', f'duration:={duration}']
    if record_dir:
        ros_args += ['-p', f'record_dir:={record_dir}']
    process = subprocess.Popen([*prefix, stream.NODE, '--ros-args', *ros_args],
                               stderr=subprocess.PIPE, text=True)
    node = rclpy.create_node('orient_traj_record_bench')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        with during(process):
            figures = stream.stream_bench(node, executor, process, rate, duration, depth)
        # The run's end (and, recording, the bag's close) comes after its last sample.
        time.sleep(1.0)
    finally:
        process.send_signal(signal.SIGINT)
        status = process.wait(timeout=20)
        log = [line.split(': ', 1)[1] for line in process.stderr.read().splitlines()
               if ('run 1 ' in line or 'real-time' in line) and ': ' in line]
        executor.shutdown()
        node.destroy_node()
    figures.update(exit=status, log=log)
    return figures


def replay_run(bag):
    """Replay `bag` into subscribers here; return (received per topic, the report lines)."""
    from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped
    node = rclpy.create_node('orient_traj_replay_bench')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    received = dict.fromkeys(stream.TOPICS, 0)

    def counter(topic):
        def callback(data):
            received[topic] += 1
        return callback

    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    for topic, msg_type in zip(stream.TOPICS, (PoseStamped, QuaternionStamped, TwistStamped)):
        node.create_subscription(msg_type, f'/orient_traj/{topic}', counter(topic), qos,
                                 raw=True)
    # Spinner waits in the middleware as spin() does, taking no CPU from the replay, and
    # stops before the node is destroyed (destroyed while spun, it may crash: rclpy#663).
    spinner = Spinner(executor)
    process = subprocess.Popen([CLI, 'replay', bag, '--report', '--wait', '20'],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = process.communicate(timeout=120)
        # What is still in flight after the replay saw everything acknowledged.
        time.sleep(0.5)
    finally:
        if process.poll() is None:
            process.kill()
        spinner.stop()
        node.destroy_node()
    if process.returncode:
        sys.exit(f'bench: replay failed: {err.strip()}')
    return received, out.strip().splitlines()


def main():
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--rounds', type=int, default=2,
                        help='alternate plain and recording runs this many times')
    options = parser.parse_args()

    rclpy.init()
    record_dir = tempfile.mkdtemp(prefix='orient_traj_bench_')
    plain, recording = [], []
    try:
        for _ in range(options.rounds):
            plain.append(node_run(options.rate, options.duration, None))
            recording.append(node_run(options.rate, options.duration, record_dir))
        bag = sorted(glob.glob(os.path.join(record_dir, 'orient_traj_*')))[-1]
        received, report = replay_run(bag)
        bag_name = os.path.basename(bag)
    finally:
        rclpy.try_shutdown()
        shutil.rmtree(record_dir, ignore_errors=True)

    expected = plain[0]['expected']
    print(f'node at {options.rate:g} Hz for {options.duration:g} s on 3 topics '
          f'({expected} samples each), subscriber in another process, '
          f'{options.rounds} round(s) alternating')
    for name, runs in (('without recording', plain), ('with recording', recording)):
        print(f'  {name}')
        for figures in runs:
            print(f'    node CPU {figures["cpu_pct"]:5.1f} % of one core; lost '
                  f'{figures["lost"]}; arrival interval p50 {figures["p50_ms"]:.3f} ms, '
                  f'p99 {figures["p99_ms"]:.3f} ms; exit {figures["exit"]}')
            for line in figures['log']:
                print(f'    node log: {line}')
    cpu_plain = sum(f['cpu_pct'] for f in plain) / len(plain)
    cpu_recording = sum(f['cpu_pct'] for f in recording) / len(recording)
    extra = cpu_recording - cpu_plain
    print(f'  recording costs {extra:+.1f} % of one core ({cpu_plain:.1f} -> '
          f'{cpu_recording:.1f} %, ratio {cpu_recording / cpu_plain:.2f})   (target < 10 %)')
    lost = sum(sum(f['lost'].values()) for f in plain + recording)
    print(f'  samples lost in all runs: {lost}   (target 0)')
    print(f'replay of {bag_name} into a subscriber in another process')
    print(f'  received {received} of {expected} per topic')
    for line in report:
        print(f'  {line}')
    print('  (target: lateness p99 < 1 ms)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
