"""Benchmark what participants joining the graph do to the node's 1 kHz stream."""
# orient_traj_node streams loop-mode runs at 1 kHz to a subscriber in this process
# (reliable, depth 1000) for --seconds, while a new participant (a bare rclpy node that
# lives --lifetime s) joins every --every s.  Prints every arrival gap of 20 ms or more,
# with the time since the last join, the samples lost (stamp n = run start + n/rate), and
# how many joins were followed by a stall of 200 ms or more.  Fast DDS, when a process
# first sends to a newcomer's shared-memory port, may hold all of that process's sends
# for a third of the port's health-check time (orient_traj/ros/middleware.py):
#   by default     every process with the node's profile (150 ms: 50 ms, at most 150);
#   --joiners-default   the joiners on Fast DDS's defaults (the node keeps its profile);
#   --default-middleware every process on Fast DDS's defaults (333 ms).
#     .venv/bin/python bench/join.py [--seconds 60] [--every 6] [--lifetime 4]
#                                    [--joiners-default | --default-middleware]
import argparse
import os
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time

import numpy as np

from bench import soak  # noqa: E402,I100
from bench import stream  # noqa: E402  (sets the ROS environment before rclpy is imported)

from orient_traj.ros import middleware  # noqa: E402,I100,I202
from orient_traj.ros.spinning import Spinner  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

# A participant that joins: a bare node of the name argv[1], for argv[2] seconds; it then
# ends as a ROS process should (node destroyed, context shut down), and on SIGUSR1 prints
# where each of its Python threads is (one statement a line, so the line says which).
PARTICIPANT = '\n'.join([
    'import faulthandler, signal, sys, time, rclpy',
    'faulthandler.register(signal.SIGUSR1, all_threads=True)',
    'rclpy.init()',
    'node = rclpy.create_node(sys.argv[1])',
    'time.sleep(float(sys.argv[2]))',
    'node.destroy_node()',
    'rclpy.shutdown()'])
#: Seconds a joiner may take past its lifetime to end, before it counts as stuck.
ENDING_S = 20.0
SHOWN_MS = 20.0
STALL_MS = 200.0


def environment(profile):
    """Return this process's environment with Fast DDS's profile `profile` (None: none)."""
    env = {name: value for name, value in os.environ.items()
           if name not in middleware.VARIABLES}
    if profile is not None:
        env[middleware.VARIABLES[0]] = profile
    return env


def where(pid, output):
    """
    Return where the stuck participant `pid` is: its Python stacks and its threads' waits.

    `output` is the file its stderr goes to; the stacks are asked for with SIGUSR1.
    """
    try:
        os.kill(pid, signal.SIGUSR1)
    except ProcessLookupError:
        return 'it has ended'
    time.sleep(1.0)
    lines = []
    for task in sorted(os.listdir(f'/proc/{pid}/task'), key=int):
        try:
            with open(f'/proc/{pid}/task/{task}/comm') as name, \
                    open(f'/proc/{pid}/task/{task}/wchan') as wait:
                lines.append(f'thread {task} {name.read().strip()}: in {wait.read() or "-"}')
        except OSError:
            continue
    output.seek(0)
    return '\n'.join([output.read().decode(errors='replace').strip()] + lines)


def joins(seconds, every, lifetime, rate=1000.0, node_profile=None,
          joiner_profile=middleware.PROFILE, context=None):
    """
    Stream while participants join; return what the subscriber saw.

    Parameters
    ----------
    seconds : float
        How long participants keep joining; the stream runs until the last has ended.
    every : float
        Seconds between two joins (the first comes 0.5 s after the first sample).
    lifetime : float
        How long each joining participant lives, s.
    rate : float
        The stream's rate, Hz.
    node_profile, joiner_profile : str or None
        The Fast DDS profile of the node and of the joiners; None gives them none (the
        node then uses its own, see `middleware`).
    context : rclpy.Context, optional
        The context of the subscriber (initialised); default rclpy's.

    Returns
    -------
    dict
        ``received``, ``lost`` (samples missing between the first and the last received),
        ``steps_exact`` (every step between received stamps one period),
        ``gaps`` (``(t, gap_ms, since_join_s)`` of each arrival gap >= SHOWN_MS, t from the
        first sample), ``joined``, ``stalled_joins`` (joins followed by a gap >= STALL_MS
        before the next), ``longest_ms``, ``exit`` (the node's exit status), ``log``,
        ``stuck`` (``(name, where)`` of each joiner that had not ended `ENDING_S` after its
        lifetime; it is killed then).

    """
    from geometry_msgs.msg import PoseStamped
    from std_srvs.srv import Trigger
    arrivals, stamps = [], []

    def received(data):
        arrivals.append(time.monotonic_ns())
        sec, nanosec = struct.unpack_from('<iI', data, 4)
        stamps.append(sec * 10**9 + nanosec)

    node = rclpy.create_node('orient_traj_join_bench', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    node.create_subscription(PoseStamped, '/orient_traj/pose', received,
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
                             raw=True)
    start = node.create_client(Trigger, '/orient_traj/start')
    process = subprocess.Popen(
        [stream.NODE, '--ros-args', '-p', f'rate:={float(rate)}', '-p', 'mode:=loop'],
        env=environment(node_profile), stderr=subprocess.PIPE, text=True)
    spinner = Spinner(executor)
    participants, joined, stuck = [], [], []
    try:
        soak.wait_until(start.service_is_ready, 30.0, 'the node')
        future = start.call_async(Trigger.Request())
        soak.wait_until(future.done, 30.0, 'the answer of ~/start')
        if not future.result().success:
            raise RuntimeError(f'~/start refused: {future.result().message}')
        soak.wait_until(lambda: stamps, 30.0, 'the first sample')
        first = time.monotonic_ns()
        for number in range(max(1, int(seconds / every))):
            time.sleep(max(0.0, (first + (0.5 + number * every) * 1e9 - time.monotonic_ns())
                           / 1e9))
            joined.append(time.monotonic_ns())
            output = tempfile.TemporaryFile()
            name = f'joining_{os.getpid()}_{number}'
            participants.append((name, output, subprocess.Popen(
                [sys.executable, '-c', PARTICIPANT, name, str(lifetime)],
                env=environment(joiner_profile), stderr=output)))
        for (name, output, participant), at in zip(participants, joined):
            try:
                participant.wait(timeout=max(
                    0.0, (at - time.monotonic_ns()) / 1e9 + lifetime + ENDING_S))
            except subprocess.TimeoutExpired:
                stuck.append((name, where(participant.pid, output)))
                participant.kill()
        time.sleep(0.5)
    finally:
        for _, output, participant in participants:
            participant.kill()
            participant.wait()
            output.close()
        process.send_signal(signal.SIGINT)
        status = process.wait(timeout=20)
        spinner.stop()
        node.destroy_node()
    count = len(stamps)
    at = np.array(arrivals[:count], dtype=np.int64)
    steps = np.diff(np.array(stamps[:count], dtype=np.int64))
    period = round(1e9 / rate)
    intervals = np.diff(at) / 1e6
    gaps, stalled = [], set()
    marks = np.array(joined, dtype=np.int64)
    for i in np.nonzero(intervals >= SHOWN_MS)[0]:
        before = np.nonzero(marks <= at[i])[0]
        since = (at[i] - marks[before[-1]]) / 1e9 if len(before) else None
        gaps.append(((at[i] - at[0]) / 1e9, float(intervals[i]), since))
        if intervals[i] >= STALL_MS and len(before):
            stalled.add(int(before[-1]))
    return {
        'received': count,
        'lost': sum(missing for _, missing in stream.gaps(stamps[:count], rate)),
        'steps_exact': bool(np.all(steps == period)), 'gaps': gaps, 'joined': len(joined),
        'stalled_joins': len(stalled), 'longest_ms': float(intervals.max(initial=0.0)),
        'exit': status, 'log': [line for line in process.stderr.read().splitlines()
                                if 'middleware' in line],
        'stuck': stuck,
    }


def main():
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--every', type=float, default=6.0)
    parser.add_argument('--lifetime', type=float, default=4.0)
    parser.add_argument('--rate', type=float, default=1000.0)
    which = parser.add_mutually_exclusive_group()
    which.add_argument('--joiners-default', action='store_true',
                       help="the joiners on Fast DDS's defaults, the node with its profile")
    which.add_argument('--default-middleware', action='store_true',
                       help="every process on Fast DDS's defaults")
    options = parser.parse_args()
    for name in ('seconds', 'every', 'lifetime', 'rate'):
        if not getattr(options, name) > 0:
            parser.error(f'--{name} must be > 0, got {getattr(options, name)}')

    work = tempfile.mkdtemp(prefix='orient_traj_join_')
    defaults = stream.fast_dds_defaults(work)
    node_profile = defaults if options.default_middleware else None
    joiner_profile = middleware.PROFILE
    if options.default_middleware or options.joiners_default:
        joiner_profile = defaults
    if options.default_middleware:
        os.environ[middleware.VARIABLES[0]] = defaults  # this process, the subscriber
    rclpy.init()
    try:
        found = joins(options.seconds, options.every, options.lifetime, options.rate,
                      node_profile, joiner_profile)
    finally:
        rclpy.try_shutdown()
        shutil.rmtree(work, ignore_errors=True)
    setting = ("every process on Fast DDS's defaults" if options.default_middleware else
               "the joiners on Fast DDS's defaults, the node and subscriber on its profile"
               if options.joiners_default else "every process on the node's profile")
    print(f'join: the node streams {options.rate:g} Hz (loop mode) to a subscriber in this '
          f'process (depth 1000); a participant joins every {options.every:g} s and lives '
          f'{options.lifetime:g} s; {setting}')
    for t, gap, since in found['gaps']:
        after = f'{since:.2f} s after a join' if since is not None else 'before the first join'
        print(f'  arrival gap {gap:6.1f} ms at {t:6.2f} s ({after})')
    for line in found['log']:
        print(f'  node log: {line.split("]: ", 1)[-1]}')
    print(f'  joins                 {found["joined"]}, followed by a stall of '
          f'{STALL_MS:g} ms or more: {found["stalled_joins"]}')
    print(f'  longest arrival gap   {found["longest_ms"]:.1f} ms')
    for name, place in found['stuck']:
        print(f'  joiner {name} had not ended {ENDING_S:g} s after its lifetime (killed); '
              f'it was at:\n    ' + place.replace('\n', '\n    '))
    print(f'  samples received      {found["received"]}, lost {found["lost"]}, stamps exact: '
          f'{"yes" if found["steps_exact"] else "NO"}; node exit {found["exit"]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
