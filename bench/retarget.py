"""Benchmark following goals at 1 kHz: a new goal every 100 ms while the node streams."""
# Two fresh orient_traj_node processes, the same parameters (slerp, scurve, least time,
# mode loop, limits, record_dir, autostart), each streaming to subscribers in this process
# (~/pose and ~/twist, deep queues): the first streams plainly, the second gets a seeded
# random unit quaternion on ~/goal every 100 ms for 10 s from this process. Over each
# 10 s window: samples lost, repeated or off the 1 ms grid; lateness (receipt - stamp);
# the CPU of the node and of its helper processes (/proc). With goals also: retarget
# latency from the bag's orient_traj.retarget.<n> records (node side) and from here (goal
# published -> the first sample of its plan received), goals followed vs sent, and the
# largest per-sample change of omega and of alpha (finite difference) against the limits.
#     .venv/bin/python bench/retarget.py [--seconds 10] [--interval 0.1] [--seed 7] [--log F]
import argparse
import gc
import glob
import os
import random
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
from orient_traj.ros import middleware

os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# Every process of the bench with the node's Fast DDS profile (orient_traj/ros/middleware.py).
os.environ.setdefault(middleware.VARIABLES[0], middleware.PROFILE)

from orient_traj.bag.reader import BagReader  # noqa: E402,I100  (after the ROS environment)
from orient_traj.bag.recorder import read_retargets  # noqa: E402
from orient_traj.text import parse_spec  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

NODE = os.path.join(os.path.dirname(sys.executable), 'orient_traj_node')
RATE = 1000.0
PERIOD_NS = 1_000_000
LIMITS = {'max_velocity': 2.0, 'max_acceleration': 6.0, 'max_jerk': 40.0}
PARAMETERS = {'rate': RATE, 'method': 'slerp', 'profile': 'scurve', 'duration': 0.0,
              'mode': 'loop', 'autostart': True, **LIMITS}
# Deep enough that a hiccup of this process is not counted as a loss of the node's.
DEPTH = 10000
# Streaming before the window opens (discovery settled, caches warm), s.
WARMUP_S = 1.0
# Spun after the window closes, for its last samples and a /diagnostics report, s.
TAIL_S = 1.5
TARGET_LATENCY_MS = 2.0
TARGET_CPU_RATIO = 1.5


def cpu_seconds(pid):
    """
    Return the user + system CPU seconds so far of process `pid` and all it started.

    The node's planner process of goals and its ~/plan helper are its own work: their CPU
    counts, and that of any child already reaped (cutime, cstime).
    """
    ticks, todo = 0, [pid]
    while todo:
        process = todo.pop()
        try:
            with open(f'/proc/{process}/stat') as stat:
                fields = stat.read().rsplit(')', 1)[1].split()
            ticks += sum(int(fields[k]) for k in (11, 12, 13, 14))
            for task in os.listdir(f'/proc/{process}/task'):
                with open(f'/proc/{process}/task/{task}/children') as listed:
                    todo += [int(child) for child in listed.read().split()]
        except (FileNotFoundError, ProcessLookupError):
            # Ended meanwhile: its parent's cutime has it from the next reading on (this
            # one may miss it, never counts it twice).
            continue
    return ticks / os.sysconf('SC_CLK_TCK')


def angular(data):
    """Return ``twist.angular`` (x, y, z) of a serialized TwistStamped (CDR little endian)."""
    (length,) = struct.unpack_from('<I', data, 12)
    # The doubles after header.frame_id are aligned to 8 from the end of the 4-byte preamble.
    linear = 4 + ((16 + length - 4 + 7) & ~7)
    return struct.unpack_from('<3d', data, linear + 24)


def stamp_of(data):
    """Return ``header.stamp`` in ns of a serialized ``*Stamped`` message."""
    sec, nanosec = struct.unpack_from('<iI', data, 4)
    return sec * 10**9 + nanosec


def percentiles(values):
    """Return (p50, p99, max) of `values`, NaN for none."""
    if not len(values):
        return (float('nan'),) * 3
    values = np.asarray(values, dtype=float)
    return (float(np.percentile(values, 50)), float(np.percentile(values, 99)),
            float(values.max()))


def random_goals(count, seed):
    """Return `count` unit quaternions (x, y, z, w), uniform on SO(3), seeded."""
    q = np.random.default_rng(seed).normal(size=(count, 4))
    return q / np.linalg.norm(q, axis=1)[:, None]


class NodeProcess:
    """An orient_traj_node subprocess whose log is read as it comes (stderr, one a line)."""

    def __init__(self, record_dir):
        ros_args = [arg for name, value in PARAMETERS.items()
                    for arg in ('-p', f'{name}:={str(value).lower()}')]
        ros_args += ['-p', f'record_dir:={record_dir}']
        self.process = subprocess.Popen([NODE, '--ros-args', *ros_args],
                                        stderr=subprocess.PIPE, text=True)
        self.pid = self.process.pid
        self.log = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.process.stderr:
            self.log.append(line.rstrip('\n'))

    def stop(self):
        """SIGINT, wait; return the exit status."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        try:
            status = self.process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.process.kill()
            status = self.process.wait()
        self._reader.join(timeout=5)
        return status


class Client:
    """This process's side: ~/pose and ~/twist as they come, ~/goal, /diagnostics."""

    def __init__(self, name):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped, TwistStamped
        self.node = rclpy.create_node(name)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.pose = []
        self.twist = []
        self.diagnostics = {}
        qos = QoSProfile(depth=DEPTH, reliability=ReliabilityPolicy.RELIABLE)

        def keep(into):
            def callback(data):
                into.append((time.time_ns(), data))
            return callback

        self.subscriptions = [
            self.node.create_subscription(PoseStamped, '/orient_traj/pose', keep(self.pose),
                                          qos, raw=True),
            self.node.create_subscription(TwistStamped, '/orient_traj/twist',
                                          keep(self.twist), qos, raw=True)]
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._diagnostics, 10)
        goal_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
        self.goal = self.node.create_publisher(PoseStamped, '/orient_traj/goal', goal_qos)

    def _diagnostics(self, msg):
        for status in msg.status:
            if status.name.startswith('orient_traj'):
                self.diagnostics = {pair.key: pair.value for pair in status.values}

    def spin_until(self, deadline_ns):
        """Spin until the wall clock reaches `deadline_ns`."""
        while (left := deadline_ns - time.time_ns()) > 0:
            self.executor.spin_once(timeout_sec=min(left / 1e9, 0.01))

    def wait_for(self, condition, timeout, what):
        """Spin until `condition()` holds; fail after `timeout` seconds."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                sys.exit(f'bench: timed out waiting for {what}')
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        """Destroy the node (after the executor)."""
        self.executor.shutdown()
        self.node.destroy_node()


def stream_figures(arrivals, window):
    """
    Return loss, grid and lateness figures of the ~/pose samples stamped in `window`.

    Parameters
    ----------
    arrivals : list of (int, bytes)
        (receipt wall time ns, serialized message) as received.
    window : (int, int)
        Stamps from the first to before the second, ns.

    """
    first, end = window
    stamps = np.array([stamp_of(data) for _, data in arrivals], dtype=np.int64)
    received = np.array([t for t, _ in arrivals], dtype=np.int64)
    inside = (stamps >= first) & (stamps < end)
    s, r = stamps[inside], received[inside]
    origin = int(s[0]) % PERIOD_NS if len(s) else 0
    grid_first = first + (origin - first) % PERIOD_NS
    expected = len(range(grid_first, end, PERIOD_NS))
    unique = np.unique(s)
    on_grid = (s - origin) % PERIOD_NS == 0
    order = np.diff(s)
    return {
        'expected': expected,
        'received': len(s),
        'lost': expected - len(unique[(unique - origin) % PERIOD_NS == 0]),
        'repeated': len(s) - len(unique),
        'off_grid': int((~on_grid).sum()),
        'out_of_order': int((order <= 0).sum()),
        'late_ms': (r - s) / 1e6,
    }


def motion_figures(arrivals):
    """
    Return the largest |omega|, per-sample |d omega| and |d alpha| of a ~/twist stream.

    alpha is the finite difference of omega; only samples one period apart are compared.
    """
    rows = sorted({stamp_of(data): angular(data) for _, data in arrivals}.items())
    stamps = np.array([stamp for stamp, _ in rows], dtype=np.int64)
    omega = np.array([w for _, w in rows], dtype=float).reshape(-1, 3)
    next_ok = np.diff(stamps) == PERIOD_NS
    d_omega = np.linalg.norm(np.diff(omega, axis=0), axis=1)[next_ok]
    alpha = np.diff(omega, axis=0) * RATE
    both = next_ok[:-1] & next_ok[1:]
    d_alpha = np.linalg.norm(np.diff(alpha, axis=0), axis=1)[both]
    return {
        'samples': len(stamps),
        'omega_max': float(np.linalg.norm(omega, axis=1).max()) if len(omega) else np.nan,
        'd_omega_max': float(d_omega.max()) if len(d_omega) else np.nan,
        'd_alpha_max': float(d_alpha.max()) if len(d_alpha) else np.nan,
    }


def start_node(name, record_dir):
    """Start a node and a client and wait until the stream reaches the client."""
    process = NodeProcess(record_dir)
    client = Client(name)
    try:
        client.wait_for(lambda: all(s.get_publisher_count() for s in client.subscriptions)
                        and client.goal.get_subscription_count() and client.pose, 30.0,
                        'the node to stream')
        client.spin_until(time.time_ns() + int(WARMUP_S * 1e9))
    except BaseException:
        process.stop()
        client.close()
        raise
    return process, client


def measure(name, record_dir, seconds, goals, interval):
    """
    Stream one node process for `seconds` (sending `goals`, one per `interval`, if any).

    Returns
    -------
    dict
        The window (ns), the node's CPU share, the client's streams, each goal's publish
        time, the last diagnostics, the node's log and exit status.

    """
    from geometry_msgs.msg import PoseStamped
    process, client = start_node(name, record_dir)
    sent_ns = []
    # This process's own garbage collections would count as the node's late samples.
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        cpu0 = cpu_seconds(process.pid)
        wall0 = time.monotonic()
        first = time.time_ns()
        end = first + int(seconds * 1e9)
        for i, q in enumerate(goals):
            client.spin_until(first + int(i * interval * 1e9))
            msg = PoseStamped()
            msg.header.frame_id = 'world'
            msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, \
                msg.pose.orientation.w = (float(v) for v in q)
            sent_ns.append(time.time_ns())
            client.goal.publish(msg)
        client.spin_until(end)
        cpu = (cpu_seconds(process.pid) - cpu0) / (time.monotonic() - wall0)
        client.spin_until(end + int(TAIL_S * 1e9))
    finally:
        gc.enable()
        gc.unfreeze()
        status = process.stop()
        client.close()
    return {'window': (first, end), 'cpu': cpu, 'pose': client.pose, 'twist': client.twist,
            'sent_ns': sent_ns, 'diagnostics': client.diagnostics, 'log': process.log,
            'exit': status}


def retarget_figures(run, goals, record_dir):
    """
    Match the bag's retarget records to the goals sent; return the latency figures.

    Returns
    -------
    dict
        ``records`` (the well-formed ones, in order), ``node_ms`` (latency_ms of each),
        ``lead_ms`` (the goal's arrival at the node -> the stamp of its first sample),
        ``e2e_ms`` (goal published here -> that sample received here), ``transport_ms``
        (published here -> arrived at the node), ``unmatched`` (records matched to no goal
        or sample), ``bags`` and ``problems`` (malformed records).

    """
    bags = sorted(glob.glob(os.path.join(record_dir, 'orient_traj_*')))
    records, problems = [], []
    for bag in bags:
        found, bad = read_retargets(BagReader(bag).metadata)
        records += found
        problems += bad
    receipt = {}
    for t, data in run['pose']:
        receipt.setdefault(stamp_of(data), t)
    e2e_ms, transport_ms, unmatched = [], [], 0
    for record in records:
        q = parse_spec(record.goal, name='goal').quaternion
        match = np.flatnonzero(np.abs(goals @ q) > 1 - 1e-9)
        if not len(match) or record.stamp_ns not in receipt:
            unmatched += 1
            continue
        sent = run['sent_ns'][match[-1]]
        e2e_ms.append((receipt[record.stamp_ns] - sent) / 1e6)
        transport_ms.append((record.received_ns - sent) / 1e6)
    return {'records': records, 'node_ms': [r.latency_ms for r in records],
            'lead_ms': [(r.stamp_ns - r.received_ns) / 1e6 for r in records],
            'e2e_ms': e2e_ms, 'transport_ms': transport_ms, 'unmatched': unmatched,
            'bags': len(bags), 'problems': problems}


def replan_ms(records):
    """
    Time each record's plan again in this process: what the planner's work alone takes.

    Returns
    -------
    (list of float, list of float)
        ms per record: the plan to its first message (the `Replan` from the same state to
        the same goal, and the first block of `splice_rows`, as the node makes it before
        the switch), and the work after the switch (the whole plan sampled, ~/path made).

    """
    from orient_traj.follow import Replan
    from orient_traj.ros import messages
    from orient_traj.ros.follow import splice_rows
    before, after = [], []
    for record in records:
        q = parse_spec(record.from_orientation, name='from_orientation').quaternion
        goal = parse_spec(record.goal, name='goal').quaternion
        began = time.perf_counter_ns()
        replan = Replan(q, record.from_velocity, record.from_acceleration, goal, RATE,
                        limits=LIMITS)
        splice_rows(replan, np.zeros(3), 'world')['pose'].stamped(0, 0)
        switched = time.perf_counter_ns()
        _, quats, _, _, _ = replan.fill()
        stamps = np.arange(len(quats), dtype=np.int64) * PERIOD_NS
        messages.SerializedPath('world', np.zeros((len(quats), 3)), quats).stamped(0, stamps)
        before.append((switched - began) / 1e6)
        after.append((time.perf_counter_ns() - switched) / 1e6)
    return before, after


def log_lines(log, *words):
    """Return the lines of `log` holding any of `words`."""
    return [line for line in log if any(word in line for word in words)]


def row(label, goals, plain='', target='', ok=None):
    """Print one line of the table: the figure with goals, without, the target, met or not."""
    verdict = '' if ok is None else ('ok' if ok else 'MISSED')
    print(f'  {label:<31} {goals:<27} {plain:<24} {target:<21} {verdict}'.rstrip())


def ms3(figures):
    """Return 'p50 / p99 / max' of three numbers, ms."""
    return ' / '.join(f'{v:.3f}' for v in figures)


def main():
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--seconds', type=float, default=10.0, help='measured window, s')
    parser.add_argument('--interval', type=float, default=0.1, help='between goals, s')
    parser.add_argument('--seed', type=int, default=7)
    parser.add_argument('--log', help='write the log of the node given goals to this file')
    options = parser.parse_args()
    count = int(round(options.seconds / options.interval))
    goals = random_goals(count, options.seed)

    load = os.getloadavg()
    began = time.monotonic()
    work = tempfile.mkdtemp(prefix='orient_traj_retarget_')
    rclpy.init()
    try:
        plain = measure('orient_traj_retarget_plain', os.path.join(work, 'plain'),
                        options.seconds, (), options.interval)
        followed = measure('orient_traj_retarget_goals', os.path.join(work, 'goals'),
                           options.seconds, goals, options.interval)
        retargets = retarget_figures(followed, goals, os.path.join(work, 'goals'))
    finally:
        rclpy.try_shutdown()
        shutil.rmtree(work, ignore_errors=True)
    wall = time.monotonic() - began
    planning, cleanup = (percentiles(ms) for ms in replan_ms(retargets['records']))

    live, calm = (stream_figures(run['pose'], run['window']) for run in (followed, plain))
    motion, motion_plain = (motion_figures(run['twist']) for run in (followed, plain))
    late, late_plain = percentiles(live['late_ms']), percentiles(calm['late_ms'])
    node_lat, e2e_lat = percentiles(retargets['node_ms']), percentiles(retargets['e2e_ms'])
    sent, taken = len(followed['sent_ns']), len(retargets['records'])
    superseded = int(followed['diagnostics'].get('goals_superseded', 0))
    errors = [line for line in followed['log'] if 'goal from ~/goal refused' in line
              or 'goal dropped' in line]
    cpu_ratio = followed['cpu'] / plain['cpu']
    beyond = int((live['late_ms'] > late_plain[1]).sum())
    exact = not (live['lost'] or live['repeated'] or live['off_grid'] or live['out_of_order'])

    def node_says(run, key):
        return run['diagnostics'].get(key, '?')

    print(f'orient_traj_node at {RATE:g} Hz, slerp/scurve least time, mode loop, '
          f'max_velocity {LIMITS["max_velocity"]:g}, max_acceleration '
          f'{LIMITS["max_acceleration"]:g}, max_jerk {LIMITS["max_jerk"]:g}, recording; '
          f'{count} random goals (seed {options.seed}), one per {options.interval * 1e3:g} '
          f'ms for {options.seconds:g} s, from another process')
    print(f'machine: {os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} '
          f'{load[2]:.2f} at the start')
    row('figure', 'with goals', 'plain stream', 'target')
    row('~/pose samples in window', f'{live["received"]} of {live["expected"]}',
        f'{calm["received"]} of {calm["expected"]}')
    row('  lost / repeated / off grid', f'{live["lost"]} / {live["repeated"]} / '
        f'{live["off_grid"]}', f'{calm["lost"]} / {calm["repeated"]} / {calm["off_grid"]}',
        'loss 0, stamps exact', exact)
    row('lateness p50/p99/max (ms)', ms3(late), ms3(late_plain), 'max <= plain p99',
        late[2] <= late_plain[1])
    row('  samples later than plain p99', f'{beyond} ({100 * beyond / live["received"]:.1f} %)',
        '1 % (its p99)')
    row('  node: late ticks, max (ms)', f'{node_says(followed, "late_ticks")}, '
        f'{node_says(followed, "max_lateness_ms")}', f'{node_says(plain, "late_ticks")}, '
        f'{node_says(plain, "max_lateness_ms")}')
    row('node+helpers CPU (% of a core)', f'{100 * followed["cpu"]:.1f}',
        f'{100 * plain["cpu"]:.1f}', f'<= {TARGET_CPU_RATIO:g}x plain',
        cpu_ratio <= TARGET_CPU_RATIO)
    row('  ratio', f'{cpu_ratio:.2f}')
    row('goals sent / followed', f'{sent} / {taken}')
    row('  superseded / other', f'{superseded} / {sent - taken - superseded}')
    row('retarget latency, node (ms)', ms3(node_lat), '', f'p99 <= {TARGET_LATENCY_MS:g}',
        node_lat[1] <= TARGET_LATENCY_MS)
    row('  end to end, here (ms)', ms3(e2e_lat), '', f'p99 <= {TARGET_LATENCY_MS:g}',
        e2e_lat[1] <= TARGET_LATENCY_MS)
    row('  goal transport (ms)', ms3(percentiles(retargets['transport_ms'])))
    row('  arrival -> first stamp (ms)', ms3(percentiles(retargets['lead_ms'])))
    row('  plan alone, here (ms)', ms3(planning))
    row('  after-switch work, here (ms)', ms3(cleanup))
    row('  records unmatched / bad', f'{retargets["unmatched"]} / {len(retargets["problems"])}')
    velocity = LIMITS['max_velocity']
    step_w, step_a = LIMITS['max_acceleration'] / RATE, LIMITS['max_jerk'] / RATE
    row('max |omega| (rad/s)', f'{motion["omega_max"]:.6f}',
        f'{motion_plain["omega_max"]:.6f}', f'<= {velocity:g}',
        motion['omega_max'] <= velocity)
    row('max |d omega| per sample', f'{motion["d_omega_max"]:.6f}',
        f'{motion_plain["d_omega_max"]:.6f}', f'<= a/rate = {step_w:g}',
        motion['d_omega_max'] <= step_w)
    row('max |d alpha| per sample', f'{motion["d_alpha_max"]:.6f}',
        f'{motion_plain["d_alpha_max"]:.6f}', f'<= j/rate = {step_a:g}',
        motion['d_alpha_max'] <= step_a)
    row('  ~/twist samples checked', f'{motion["samples"]}', f'{motion_plain["samples"]}')
    row('bags / node exit status', f'{retargets["bags"]} / {followed["exit"]}',
        f'1 / {plain["exit"]}')
    print(f'wall time {wall:.1f} s')
    for name, run in (('plain', plain), ('goals', followed)):
        bad = [line for line in run['log'] if '[ERROR]' in line or '[WARN]' in line]
        print(f'node log ({name}): {len(run["log"])} lines, {len(bad)} errors or warnings '
              f'({len(errors) if run is followed else 0} of them after a goal)')
        for line in bad[:3]:
            print(f'  {line}')
    for line in [line for line in followed['log'] if ' follows ' in line][:2]:
        print(f'  e.g. {line}')
    if options.log:
        with open(options.log, 'w', encoding='utf-8') as out:
            out.write('\n'.join(followed['log']) + '\n')
    for problem in retargets['problems'][:3]:
        print(f'  bad record: {problem}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
