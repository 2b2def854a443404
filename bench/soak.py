"""Soak the node: long loop-mode streaming with recording; its memory, fds, loss and bags."""
# orient_traj_node streams loop-mode runs at 1 kHz with record_dir set, restarted every
# --run-seconds (so bags are opened and closed too), for --seconds in all.  A subscriber
# in this process checks every sample of every loop on ~/pose, ~/orientation and ~/twist:
# stamp n of a run = run start + n/rate exactly, across loop ends, and each loop's bytes
# (apart from the stamp) the same as the first loop's.  The node's RSS and open fds are
# sampled every second and at every run end; after the runs every bag is read back and
# checked the same way.
#     .venv/bin/python bench/soak.py [--seconds 600] [--run-seconds 120] [--rate 1000]
import argparse
import fractions
import glob
import os
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time

import numpy as np

from bench import stream  # noqa: E402,I100  (sets the ROS environment before rclpy is imported)

from orient_traj.ros.spinning import Spinner  # noqa: E402,I100,I202
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

# Deep enough that a hiccup of this process is not counted as a loss of the node's.
SUBSCRIBER_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
# Anomalies kept per topic for the report (all are counted).
KEPT = 5


def stamp_offsets(rate, n):
    """
    Return the exact offsets n/rate of samples ``0..n-1`` in ns, rounded to nearest.

    Parameters
    ----------
    rate : float
        Samples per second, read as the fraction it spells (1000.0 -> 1000/1).
    n : int
        Number of samples.

    Returns
    -------
    numpy.ndarray
        (n,) int64 ns.

    """
    period = fractions.Fraction(10**9) / fractions.Fraction(str(rate))
    j = np.arange(n, dtype=object)
    return np.array((2 * j * period.numerator + period.denominator)
                    // (2 * period.denominator), dtype=np.int64)


def header_stamp(data):
    """Return the header stamp in ns of a serialized ``*Stamped`` message (CDR LE)."""
    sec, nanosec = struct.unpack_from('<iI', data, 4)
    return sec * 10**9 + nanosec


class Tally:
    """
    Check one topic's samples of one run as they come, in O(1) per sample.

    Parameters
    ----------
    offsets : numpy.ndarray
        Exact offsets of the samples from the run start, in ns (long enough for the run).
    count : int
        Samples per loop.

    """

    def __init__(self, offsets, count):
        self.offsets = offsets
        self.count = count
        self.received = 0
        self.first = None
        self.last = None
        self.bad_stamps = 0
        self.bad_bodies = 0
        self.examples = []
        self._bodies = []

    def add(self, data):
        """Take the next serialized message."""
        stamp = header_stamp(data)
        n = self.received
        if self.first is None:
            self.first = stamp
        if n >= len(self.offsets) or stamp != self.first + int(self.offsets[n]):
            self.bad_stamps += 1
            if len(self.examples) < KEPT:
                expected = self.first + int(self.offsets[n]) if n < len(self.offsets) else None
                self.examples.append(f'sample {n}: stamp {stamp}, expected {expected}')
        # After the stamp: frame_id and the sample itself, the same in every loop.
        body = data[12:]
        if n < self.count:
            self._bodies.append(body)
        elif body != self._bodies[n % self.count]:
            self.bad_bodies += 1
            if len(self.examples) < KEPT:
                self.examples.append(f'sample {n} (loop {n // self.count}, index '
                                     f'{n % self.count}) differs from loop 0')
        self.last = stamp
        self.received = n + 1

    def problems(self, published):
        """Return what is wrong with this topic's run of `published` samples (list of str)."""
        found = []
        if self.received != published:
            found.append(f'{self.received} of {published} samples')
        if self.bad_stamps:
            found.append(f'{self.bad_stamps} stamps off the schedule')
        if self.bad_bodies:
            found.append(f'{self.bad_bodies} samples unlike loop 0')
        return found + self.examples


def rss_bytes(pid):
    """Return the resident set size of process `pid` in bytes."""
    with open(f'/proc/{pid}/status') as status:
        for line in status:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) * 1024
    raise RuntimeError(f'no VmRSS for process {pid}')


def fd_count(pid):
    """Return the number of open file descriptors of process `pid`."""
    return len(os.listdir(f'/proc/{pid}/fd'))


def wait_until(condition, timeout, what):
    """Sleep until `condition()` holds; raise TimeoutError naming `what` after `timeout` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f'timed out after {timeout:g} s waiting for {what}')
        time.sleep(0.01)


def call(client, request, timeout=10.0):
    """Call a service whose node spins in another thread; return the answer."""
    future = client.call_async(request)
    wait_until(future.done, timeout, f'the answer of {client.srv_name}')
    return future.result()


def check_bag(path, offsets, count, published):
    """
    Read one run's bag back and check it as the subscriber checked the live stream.

    Parameters
    ----------
    path : str
        The bag directory.
    offsets : numpy.ndarray
        Exact sample offsets in ns.
    count : int
        Samples per loop.
    published : int
        Samples the node said it published in the run.

    Returns
    -------
    (int, list of str)
        Messages read, and the problems found (empty: the bag is whole and exact).

    """
    from orient_traj.bag.reader import BagReader
    problems = []
    reader = BagReader(path)
    if reader.truncated or reader.metadata_yaml is None:
        problems.append('not closed properly (truncated or no metadata.yaml)')
    tallies = {f'/orient_traj/{topic}': Tally(offsets, count) for topic in stream.TOPICS}
    read = 0
    for message in reader.messages():
        read += 1
        tally = tallies.get(message.topic)
        if tally is None:
            continue
        if header_stamp(message.data) != message.log_time:
            problems.append(f'{message.topic}: log time {message.log_time} is not the stamp')
        tally.add(message.data)
    for name, tally in tallies.items():
        problems += [f'{name}: {problem}' for problem in tally.problems(published)]
    for name in ('/orient_traj/path', '/orient_traj/markers'):
        got = reader.topics[name].message_count if name in reader.topics else 0
        if got != 1:
            problems.append(f'{name}: {got} messages, not 1')
    return read, problems


def soak(seconds, run_seconds, rate, loop_duration, warmup, record_dir, log_path,
         context=None, sample_interval=1.0):
    """
    Soak a node subprocess and return its figures.

    Parameters
    ----------
    seconds : float
        Streaming time in all.
    run_seconds : float
        Length of each run (the last one gets what is left).
    rate : float
        Streaming rate in Hz.
    loop_duration : float
        The trajectory's duration: one loop is round(loop_duration*rate)+1 samples.
    warmup : float
        Seconds of streaming before the memory baseline (taken at the first run end
        at or after it).
    record_dir : str
        The node's record_dir.
    log_path : str
        Where the node's stderr goes.
    context : rclpy.Context, optional
        An initialized context for the subscriber (default: the global one).
    sample_interval : float, optional
        Seconds between RSS/fd samples.

    Returns
    -------
    dict
        ``runs`` (per run: samples published and lost per topic, problems, RSS and fds
        at its end, its bag),
        ``rss`` and ``fds`` samples ``(t, value)``, ``baseline_run``, ``bags`` (per bag:
        messages read, problems), ``exit`` (the node's exit status), ``log`` (its
        run lines) and ``cpu_pct`` (the node's CPU over the soak, share of one core).

    """
    from std_srvs.srv import Trigger
    count = round(loop_duration * rate) + 1
    runs_n = max(1, int(np.ceil(seconds / run_seconds - 1e-9)))
    # Enough offsets for the longest run, with a margin for the stop's latency.
    offsets = stamp_offsets(rate, int((run_seconds + 10.0) * rate) + count)
    log = open(log_path, 'w')
    process = subprocess.Popen(
        [stream.NODE, '--ros-args', '-p', f'rate:={float(rate)}', '-p',
         f'duration:={float(loop_duration)}', '-p', 'mode:=loop', '-p',
         f'record_dir:={record_dir}'], stderr=log)
    node = rclpy.create_node('orient_traj_soak', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    current = {}

    def receiver(topic):
        def callback(data):
            current[topic].add(data)
        return callback

    from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped
    subscriptions = [
        node.create_subscription(msg_type, f'/orient_traj/{topic}', receiver(topic),
                                 SUBSCRIBER_QOS, raw=True)
        for topic, msg_type in zip(stream.TOPICS, (PoseStamped, QuaternionStamped,
                                                   TwistStamped))]
    start = node.create_client(Trigger, '/orient_traj/start')
    stop = node.create_client(Trigger, '/orient_traj/stop')
    # Spinner waits in the middleware as spin() does, taking no CPU from the node, and
    # stops before the node is destroyed (destroyed while spun, it may crash: rclpy#663).
    spinner = Spinner(executor)
    figures = {'runs': [], 'rss': [], 'fds': [], 'bags': []}
    try:
        wait_until(lambda: start.service_is_ready() and stop.service_is_ready() and all(
            s.get_publisher_count() for s in subscriptions), 30.0, 'the node')
        began = time.monotonic()
        cpu0 = stream.cpu_seconds(process.pid)
        streamed = 0.0
        for number in range(1, runs_n + 1):
            length = min(run_seconds, seconds - streamed)
            for topic in stream.TOPICS:
                current[topic] = Tally(offsets, count)
            answer = call(start, Trigger.Request())
            if not answer.success:
                raise RuntimeError(f'~/start refused: {answer.message}')
            bag = answer.message.rsplit('recording to ', 1)[-1] if (
                'recording to ' in answer.message) else None
            run_began = time.monotonic()
            while time.monotonic() < run_began + length:
                time.sleep(min(sample_interval, max(0.0, run_began + length - time.monotonic())))
                t = time.monotonic() - began
                figures['rss'].append((t, rss_bytes(process.pid)))
                figures['fds'].append((t, fd_count(process.pid)))
            answer = call(stop, Trigger.Request())
            published = int(answer.message.split(' after ')[1].split()[0])
            streamed += length
            tallies = dict(current)
            try:
                wait_until(lambda: all(t.received >= published for t in tallies.values()),
                           10.0, 'the last samples of the run')
            except TimeoutError:
                pass  # reported as lost samples below
            problems = [f'{topic}: {problem}' for topic, tally in tallies.items()
                        for problem in tally.problems(published)]
            lost = sum(max(0, published - tally.received) for tally in tallies.values())
            figures['runs'].append({
                'number': number, 'seconds': length, 'published': published,
                'loops': published / count, 'lost': lost, 'problems': problems, 'bag': bag,
                'first_stamp': tallies['pose'].first,
                'rss': rss_bytes(process.pid), 'fds': fd_count(process.pid),
                'streamed': streamed})
        figures['cpu_pct'] = 100 * (stream.cpu_seconds(process.pid) - cpu0) / (
            time.monotonic() - began)
    finally:
        process.send_signal(signal.SIGINT)
        try:
            figures['exit'] = process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            figures['exit'] = process.wait()
        log.close()
        spinner.stop()
        node.destroy_node()
    with open(log_path) as text:
        figures['log'] = [line.split(': ', 1)[1].strip() for line in text
                          if ': run ' in line]
    baseline = next((run for run in figures['runs'] if run['streamed'] >= warmup),
                    figures['runs'][0])
    figures['baseline_run'] = baseline['number']
    bags = sorted(glob.glob(os.path.join(record_dir, '*', 'metadata.yaml')))
    figures['bag_dirs'] = len(glob.glob(os.path.join(record_dir, '*')))
    for run in figures['runs']:
        if run['bag'] is None or run['bag'] not in [os.path.dirname(b) for b in bags]:
            figures['bags'].append((0, [f'run {run["number"]}: no closed bag ({run["bag"]})']))
            continue
        figures['bags'].append(check_bag(run['bag'], offsets, count, run['published']))
    return figures


def summary(figures):
    """
    Reduce the soak's figures to the numbers it is judged by.

    Returns
    -------
    dict
        ``rss_growth`` (bytes, last run end minus the baseline run end), ``rss_peak_growth``
        (largest sample after the baseline minus it), ``rss_slope`` (bytes per minute,
        least squares over the samples after the baseline), ``fd_growth`` (last run end
        minus the baseline run end), ``fd_run_ends`` (the fd count at every run end),
        ``lost`` (samples missing, all runs and topics), ``problems`` (all, live and bags)
        and ``published`` (samples per topic in all).

    """
    runs = figures['runs']
    base = runs[figures['baseline_run'] - 1]
    t_base = sum(run['seconds'] for run in runs[:base['number']])
    after = [(t, v) for t, v in figures['rss'] if t >= t_base]
    slope = 0.0
    if len(after) > 2:
        t, v = np.array(after, dtype=float).T
        slope = float(np.polyfit(t / 60.0, v, 1)[0])
    problems = [f'run {run["number"]}: {p}' for run in runs for p in run['problems']]
    problems += [p for _, found in figures['bags'] for p in found]
    if figures['exit'] != 0:
        problems.append(f'node exit status {figures["exit"]} after SIGINT')
    return {
        'rss_growth': runs[-1]['rss'] - base['rss'],
        'rss_peak_growth': max((v for _, v in after), default=base['rss']) - base['rss'],
        'rss_slope': slope,
        'fd_growth': runs[-1]['fds'] - base['fds'],
        'fd_run_ends': [run['fds'] for run in runs],
        'lost': sum(run['lost'] for run in runs),
        'problems': problems,
        'published': sum(run['published'] for run in runs),
    }


def main():
    """Run the soak and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--seconds', type=float, default=600.0)
    parser.add_argument('--run-seconds', type=float, default=120.0)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--loop-duration', type=float, default=2.0,
                        help='the trajectory: one loop lasts this long')
    parser.add_argument('--warmup', type=float, default=60.0,
                        help='seconds of streaming before the memory baseline')
    options = parser.parse_args()

    work = tempfile.mkdtemp(prefix='orient_traj_soak_')
    record_dir = os.path.join(work, 'bags')
    rclpy.init()
    try:
        figures = soak(options.seconds, options.run_seconds, options.rate,
                       options.loop_duration, options.warmup, record_dir,
                       os.path.join(work, 'node.log'))
        size = sum(os.path.getsize(p) for p in glob.glob(os.path.join(record_dir, '*', '*')))
    finally:
        rclpy.try_shutdown()
        shutil.rmtree(work, ignore_errors=True)
    found = summary(figures)
    runs = figures['runs']
    count = round(options.loop_duration * options.rate) + 1
    print(f'soak: {sum(r["seconds"] for r in runs):g} s of loop-mode streaming at '
          f'{options.rate:g} Hz with recording, {len(runs)} runs of up to '
          f'{options.run_seconds:g} s, loops of {count} samples; subscriber in another '
          f'process; load average before/after: see `uptime`')
    for run in runs:
        print(f'  run {run["number"]}: {run["published"]} samples per topic '
              f'({run["loops"]:.2f} loops), RSS {run["rss"] / 2**20:.2f} MiB, '
              f'{run["fds"]} fds at its end, problems: {len(run["problems"])}')
    for line in figures['log']:
        print(f'  node log: {line}')
    print(f'  node CPU              {figures["cpu_pct"]:.1f} % of one core')
    print(f'  samples lost          {found["lost"]} of {3 * found["published"]}   (target 0)')
    print(f'  stamps                every sample at run start + n/rate exactly, across loop '
          f'ends: {"yes" if not found["problems"] else "NO"}')
    print(f'  RSS growth            {found["rss_growth"] / 2**20:+.3f} MiB from the end of run '
          f'{figures["baseline_run"]} (after {options.warmup:g} s warm-up) to the last run '
          f'end   (target < 5 MB)')
    print(f'  RSS peak growth       {found["rss_peak_growth"] / 2**20:+.3f} MiB; trend '
          f'{found["rss_slope"] / 2**20 * 10:+.3f} MiB per 10 min (least squares)')
    print(f'  fd growth             {found["fd_growth"]:+d} (at run ends: '
          f'{found["fd_run_ends"]})   (target 0)')
    print(f'  bags                  {len(figures["bags"])} read back, '
          f'{sum(n for n, _ in figures["bags"])} messages, {size / 2**20:.1f} MiB, '
          f'problems: {sum(len(p) for _, p in figures["bags"])}')
    print(f'  node exit status after SIGINT: {figures["exit"]}')
    for problem in found['problems'][:20]:
        print(f'  PROBLEM: {problem}')
    return 1 if found['problems'] else 0


if __name__ == '__main__':
    sys.exit(main())
