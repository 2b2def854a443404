"""Benchmark the node: 1 kHz streaming to another process, and ~/plan latency."""
# Starts orient_traj_node as a subprocess, subscribes to ~/pose, ~/orientation and ~/twist
# from this process, runs 10 s at 1 kHz, and prints samples lost, span error, arrival
# interval p50/p99, the node's CPU, and the round trip of a 1,000-sample ~/plan (with the
# node-side share of it, timed in this process).
#     .venv/bin/python bench/stream.py [--rate 1000] [--duration 10]
import argparse
import gc
import os
import random
import signal
import struct
import subprocess
import sys
import time

import numpy as np
from orient_traj.ros import middleware

os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# Every process of the bench (and the node it starts) with the node's Fast DDS profile,
# as README's Limits advise (orient_traj/ros/middleware.py).
os.environ.setdefault(middleware.VARIABLES[0], middleware.PROFILE)

import rclpy  # noqa: E402  (after the ROS environment above)
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

NODE = os.path.join(os.path.dirname(sys.executable), 'orient_traj_node')
TOPICS = ('pose', 'orientation', 'twist')


def fast_dds_defaults(directory):
    """
    Write a Fast DDS profile that changes nothing into `directory`; return its path.

    Given as ``FASTRTPS_DEFAULT_PROFILES_FILE``, it puts a process on Fast DDS's defaults
    (its participant profile is not the default one), and the node leaves it be.

    """
    path = os.path.join(directory, 'fastdds_defaults.xml')
    with open(path, 'w') as out:
        out.write('<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">'
                  '<participant profile_name="unused"><rtps/></participant></profiles>\n')
    return path


def cpu_seconds(pid):
    """Return user + system CPU seconds of process `pid` so far."""
    with open(f'/proc/{pid}/stat') as stat:
        fields = stat.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def wait_for(condition, executor, timeout, what):
    """Spin `executor` until `condition()` holds; fail after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            sys.exit(f'bench: timed out waiting for {what}')
        executor.spin_once(timeout_sec=0.05)


def call(client, request, executor, timeout=10.0):
    """Call a service and spin until the answer arrives."""
    future = client.call_async(request)
    wait_for(future.done, executor, timeout, client.srv_name)
    return future.result()


def gaps(stamps, rate):
    """
    Return ``(sample, count)`` of each run of samples missing between two received ones.

    `sample` counts from the first stamp received. What a run lost and is not in these
    was lost before the first sample received or after the last one.

    """
    received = np.array(sorted(set(stamps)), dtype=np.int64)
    if len(received) < 2:
        return []
    numbers = np.rint((received - received[0]) * (rate / 1e9)).astype(np.int64)
    steps = np.diff(numbers)
    return [(int(numbers[k]) + 1, int(steps[k]) - 1) for k in np.flatnonzero(steps > 1)]


def stream_bench(node, executor, process, rate, duration, depth=10):
    """
    Stream one run and return the figures.

    The subscriptions keep `depth` messages; ``stamps`` (per topic, as received) and
    ``window_ns`` (first and last ~/pose arrival, monotonic) come with the figures.

    """
    from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped
    from std_srvs.srv import Trigger
    arrivals = {topic: [] for topic in TOPICS}
    stamps = {topic: [] for topic in TOPICS}

    def receiver(topic):
        def callback(data):
            arrivals[topic].append(time.monotonic_ns())
            sec, nanosec = struct.unpack_from('<iI', data, 4)
            stamps[topic].append(sec * 10**9 + nanosec)
        return callback

    qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
    subscriptions = [
        node.create_subscription(msg_type, f'/orient_traj/{topic}', receiver(topic), qos,
                                 raw=True)
        for topic, msg_type in zip(TOPICS, (PoseStamped, QuaternionStamped, TwistStamped))]
    start = node.create_client(Trigger, '/orient_traj/start')
    wait_for(lambda: start.service_is_ready() and all(
        s.get_publisher_count() for s in subscriptions), executor, 20.0, 'the node')
    expected = round(duration * rate) + 1
    # This process's own garbage collections (20 ms and more, with all of rclpy loaded)
    # would count as the node's late samples: none while the stream runs.
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        cpu0, wall0 = cpu_seconds(process.pid), time.monotonic()
        answer = call(start, Trigger.Request(), executor)
        if not answer.success:
            sys.exit(f'bench: ~/start refused: {answer.message}')
        wait_for(lambda: all(len(s) >= expected for s in stamps.values()) or
                 time.monotonic() > wall0 + duration * 1.5 + 3.0, executor,
                 duration * 2 + 10, 'the samples')
        cpu = (cpu_seconds(process.pid) - cpu0) / (time.monotonic() - wall0)
    finally:
        gc.enable()
        gc.unfreeze()
    pose = np.array(arrivals['pose'], dtype=np.int64)
    intervals = np.diff(pose) / 1e6
    span = (pose[-1] - pose[0]) / 1e9
    planned = (expected - 1) / rate
    return {
        'expected': expected,
        'lost': {t: expected - len(set(stamps[t])) for t in TOPICS},
        'gaps': {t: gaps(stamps[t], rate) for t in TOPICS},
        'stamp_steps_ns': sorted({int(d) for d in np.diff(stamps['pose'])})[:4],
        'span_error_pct': 100 * abs(span - planned) / planned,
        'p50_ms': float(np.percentile(intervals, 50)),
        'p99_ms': float(np.percentile(intervals, 99)),
        'max_ms': float(intervals.max()),
        'cpu_pct': 100 * cpu,
        'stamps': {t: np.array(stamps[t], dtype=np.int64) for t in TOPICS},
        'window_ns': (int(pose[0]), int(pose[-1])),
    }


def plan_bench(node, executor, samples, repeats):
    """Time ~/plan for a `samples`-sample plan: round trip from here."""
    from nav_msgs.srv import GetPlan
    from rcl_interfaces.srv import SetParameters
    setter = node.create_client(SetParameters, '/orient_traj/set_parameters')
    plan = node.create_client(GetPlan, '/orient_traj/plan')
    wait_for(lambda: setter.service_is_ready() and plan.service_is_ready(), executor, 10.0,
             'the services')
    request = SetParameters.Request(parameters=[
        Parameter('rate', value=1000.0).to_parameter_msg(),
        Parameter('duration', value=(samples - 1) / 1000.0).to_parameter_msg()])
    results = call(setter, request, executor).results
    if not all(r.successful for r in results):
        sys.exit(f'bench: parameters refused: {[r.reason for r in results]}')
    ask = GetPlan.Request()
    ask.start.pose.orientation.w = ask.goal.pose.orientation.w = 0.0  # all zero: parameters
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        answer = call(plan, ask, executor)
        times.append(time.perf_counter() - began)
        if len(answer.plan.poses) != samples:
            sys.exit(f'bench: ~/plan gave {len(answer.plan.poses)} poses, not {samples}')
    return np.array(times) * 1e3


def node_side_plan(samples, repeats):
    """Time the ~/plan answer in this process (no transport, no client decode)."""
    from nav_msgs.srv import GetPlan
    from rclpy.serialization import deserialize_message, serialize_message

    from orient_traj.ros import parameters, plan_server
    values = {name: parameters.default(name).value for name in parameters.NAMES}
    values.update(rate=1000.0, duration=(samples - 1) / 1000.0)
    logger = rclpy.logging.get_logger('bench')
    ask = GetPlan.Request()
    ask.start.pose.orientation.w = ask.goal.pose.orientation.w = 0.0
    callback, convert, decode = [], [], []
    for _ in range(repeats):
        began = time.perf_counter()
        answer = GetPlan.Response(plan=plan_server.answer(values, ask, time.time_ns(), logger))
        middle = time.perf_counter()
        data = serialize_message(answer)  # what rclpy does to send the answer
        sent = time.perf_counter()
        deserialize_message(data, GetPlan.Response)  # what the Python client does
        callback.append(middle - began)
        convert.append(sent - middle)
        decode.append(time.perf_counter() - sent)
    return [np.array(times) * 1e3 for times in (callback, convert, decode)]


def main():
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--plan-samples', type=int, default=1000)
    parser.add_argument('--repeats', type=int, default=100)
    options = parser.parse_args()

    process = subprocess.Popen(
        [NODE, '--ros-args', '-p', f'rate:={options.rate}', '-p',
         f'duration:={options.duration}'], stderr=subprocess.PIPE, text=True)
    rclpy.init()
    node = rclpy.create_node('orient_traj_bench')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        figures = stream_bench(node, executor, process, options.rate, options.duration)
        plan_ms = plan_bench(node, executor, options.plan_samples, options.repeats)
        callback_ms, convert_ms, decode_ms = node_side_plan(options.plan_samples, options.repeats)
    finally:
        process.send_signal(signal.SIGINT)
        status = process.wait(timeout=10)
        run_end = [line.split(': ', 1)[1] for line in process.stderr.read().splitlines()
                   if 'run 1 completed' in line]
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()

    print(f'streaming {options.rate:g} Hz for {options.duration:g} s on 3 topics '
          f'({figures["expected"]} samples each), subscriber in another process')
    print(f'  samples lost          {figures["lost"]}   (target 0)')
    print(f'  stamp steps (ns)      {figures["stamp_steps_ns"]}')
    print(f'  span error            {figures["span_error_pct"]:.3f} %   (target < 2 %)')
    print(f'  arrival interval      p50 {figures["p50_ms"]:.3f} ms, p99 {figures["p99_ms"]:.3f} '
          f'ms, max {figures["max_ms"]:.3f} ms   (target p99 < 2 ms)')
    print(f'  node CPU              {figures["cpu_pct"]:.1f} % of one core')
    print(f'  node log              {run_end[0] if run_end else "no run-end line"}')
    print(f'GetPlan({options.plan_samples}) x {options.repeats}')
    print(f'  round trip            p50 {np.median(plan_ms):.2f} ms, '
          f'p99 {np.percentile(plan_ms, 99):.2f} ms')
    print(f'  node side             p50 {np.median(callback_ms + convert_ms):.2f} ms, '
          f'p99 {np.percentile(callback_ms + convert_ms, 99):.2f} ms   (target < 10 ms): '
          f'callback {np.median(callback_ms):.2f} + answer serialization '
          f'{np.median(convert_ms):.2f}')
    print(f'  Python client decode  p50 {np.median(decode_ms):.2f} ms   (rclpy building '
          f'{options.plan_samples} PoseStamped objects; part of the round trip)')
    print(f'node exit status after SIGINT: {status}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
