"""Benchmark the node under load: a recorded 1 kHz stream while 8 clients call ~/plan."""
# Each round streams one run from a fresh orient_traj_node (1 kHz, record_dir set) to a
# subscriber in this process twice: unloaded, then while --clients plan clients call
# ~/plan back to back (8 separate processes by default; --threads puts them in one other
# process as threads, each with its own node).  Per run: samples lost (live and in the
# bag), stamps exact (sample i = first + i/rate to the ns, in order), arrival interval
# p50/p99 and the loaded/unloaded p99 ratio; ~/plan latency p50/p99 from the clients,
# counting the calls made while the stream ran.  ~/plan answers the configured
# trajectory, i.e. the streamed run: round(duration*rate)+1 poses.
# --realtime P runs the node under `chrt -f P` (see orient_traj/ros/realtime.py) and this
# process's subscriber at SCHED_FIFO P too, as a robot's controller would be; the plan
# clients go back to ordinary scheduling.  Every process uses the node's Fast DDS profile
# (orient_traj/ros/middleware.py); --default-middleware gives them all Fast DDS's defaults
# instead, to compare.
#     .venv/bin/python bench/load.py [--rate 1000] [--duration 10] [--clients 8] [--rounds 2]
#                                    [--threads] [--realtime 50] [--default-middleware]
import argparse
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

# record_replay sets the ROS environment before rclpy is imported.
from bench import record_replay  # noqa: E402,I100
from bench import soak  # noqa: E402
from bench import stream  # noqa: E402

from orient_traj.ros import middleware, realtime  # noqa: E402,I100,I202
import rclpy  # noqa: E402


def client_loop(index, stop, calls, ready):
    """
    Call ~/plan back to back from a node of its own until `stop` is set.

    Parameters
    ----------
    index : int
        Makes the node name unique in this process.
    stop : threading.Event
        Ends the loop (after the call in flight).
    calls : list
        Gets ``(sent_ns, latency_ns, poses)`` per call; poses is -1 for a timeout.
    ready : callable
        Called once, after the first answer.

    """
    from nav_msgs.srv import GetPlan
    from rclpy.executors import SingleThreadedExecutor
    node = rclpy.create_node(f'orient_traj_load_client_{os.getpid()}_{index}')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    client = node.create_client(GetPlan, '/orient_traj/plan')
    request = GetPlan.Request()
    request.start.pose.orientation.w = request.goal.pose.orientation.w = 0.0  # parameters
    try:
        if not client.wait_for_service(timeout_sec=30.0):
            return
        while not stop.is_set():
            sent = time.monotonic_ns()
            future = client.call_async(request)
            executor.spin_until_future_complete(future, timeout_sec=20.0)
            answer = future.result() if future.done() else None
            calls.append((sent, time.monotonic_ns() - sent,
                          -1 if answer is None else len(answer.plan.poses)))
            if len(calls) == 1:
                ready()
    finally:
        executor.shutdown()
        node.destroy_node()


def client_main(threads):
    """
    Run `threads` plan clients in this process until stdin closes; print their calls.

    Prints ``ready`` once per client after its first answer, then one JSON line: the
    list of ``(sent_ns, latency_ns, poses)`` of every call.

    """
    realtime.normal_scheduling()  # started by a --realtime bench, it is load all the same
    rclpy.init()
    stop = threading.Event()
    lock = threading.Lock()
    lists = [[] for _ in range(threads)]

    def ready():
        with lock:
            print('ready', flush=True)

    workers = [threading.Thread(target=client_loop, args=(k, stop, lists[k], ready))
               for k in range(threads)]
    for worker in workers:
        worker.start()
    sys.stdin.read()
    stop.set()
    for worker in workers:
        worker.join()
    rclpy.try_shutdown()
    print(json.dumps([call for calls in lists for call in calls]), flush=True)
    return 0


@contextlib.contextmanager
def plan_load(clients, threads, results):
    """
    Keep `clients` ~/plan clients calling while the block runs; their calls go in `results`.

    Parameters
    ----------
    clients : int
        How many clients.
    threads : bool
        All in one process (threads with a node each) rather than a process each.
    results : list
        Gets every ``(sent_ns, latency_ns, poses)`` when the block ends.

    """
    sizes = [clients] if threads else [1] * clients
    processes = _clients(sizes)
    try:
        yield
    finally:
        for process in processes:
            process.stdin.close()
        for process in processes:
            lines = process.stdout.read().strip().splitlines()
            process.wait(timeout=60)
            if lines:
                results.extend(json.loads(lines[-1]))


def _clients(sizes, tries=2):
    """
    Start a client process of each size; return them once every client had an answer.

    One whose process ends before that (it has happened once in CI, with nothing on
    stderr) is said on stderr, with its exit status, and every client is started again,
    `tries` times in all.
    """
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for attempt in range(1, tries + 1):
        processes = [subprocess.Popen(
            [sys.executable, '-m', 'bench.load', '--client', str(size)], cwd=root,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True) for size in sizes]
        why = None
        for process, size in zip(processes, sizes):
            for _ in range(size):
                line = process.stdout.readline()
                if line.strip() != 'ready':
                    why = f'printed {line!r}' if line else \
                        f'ended with status {process.wait(timeout=60)}'
                    break
            if why:
                break
        if why is None:
            return processes
        for process in processes:
            process.kill()
            process.wait()
            process.stdin.close()
            process.stdout.close()
        print(f'a plan client did not get its first answer (it {why}); try {attempt} of '
              f'{tries}', file=sys.stderr, flush=True)
    raise RuntimeError(f'a plan client did not get its first answer in {tries} tries')


def check_run(figures, rate, duration, record_dir):
    """
    Add loss, stamp exactness and the bag's check to one run's figures.

    Returns
    -------
    dict
        `figures` with ``exact`` (every topic: each stamp received is the first + i/rate
        for some i, to the ns, in increasing order; with no loss, i = 0, 1, 2...),
        ``bag`` (messages read, problems) and ``bag_path``.

    """
    expected = figures['expected']
    offsets = soak.stamp_offsets(rate, expected)
    figures['exact'] = all(
        len(s) and np.isin(s - s[0], offsets).all() and (np.diff(s) > 0).all()
        for s in figures['stamps'].values())
    paths = [line.rsplit(' in ', 1)[1] for line in figures['log'] if ' recorded ' in line]
    figures['bag_path'] = paths[0] if paths else None
    if figures['bag_path'] and os.path.isdir(figures['bag_path']):
        figures['bag'] = soak.check_bag(figures['bag_path'], offsets, expected, expected)
    else:
        figures['bag'] = (0, [f'no bag in {record_dir}'])
    return figures


def latency(calls, window_ns, expected):
    """
    Reduce the clients' calls made while the stream ran to latency figures.

    Returns
    -------
    dict
        ``calls`` (in the window), ``per_s`` (calls per second), ``p50_ms``, ``p99_ms``,
        ``max_ms``, ``bad`` (answers without `expected` poses), ``unanswered`` (calls
        with no answer in 20 s).

    """
    first, last = window_ns
    inside = [(lat, poses) for sent, lat, poses in calls if first <= sent <= last]
    lat = np.array([lat for lat, _ in inside], dtype=float) / 1e6
    return {
        'calls': len(inside),
        'per_s': len(inside) / ((last - first) / 1e9),
        'p50_ms': float(np.percentile(lat, 50)) if len(lat) else float('nan'),
        'p99_ms': float(np.percentile(lat, 99)) if len(lat) else float('nan'),
        'max_ms': float(lat.max()) if len(lat) else float('nan'),
        'bad': sum(1 for _, poses in inside if poses not in (expected, -1)),
        'unanswered': sum(1 for _, poses in inside if poses == -1),
    }


def load_rounds(rate, duration, clients, threads, rounds, work, depth=10, prefix=()):
    """
    Run `rounds` pairs of (unloaded, loaded) recorded runs; return both lists of figures.

    Each loaded run's figures get ``plan`` (see :func:`latency`) and ``clients`` (every
    call the clients made); `prefix` goes before the node's command.

    """
    unloaded, loaded = [], []
    for number in range(rounds):
        for name, runs in (('unloaded', unloaded), ('loaded', loaded)):
            record_dir = os.path.join(work, f'{name}_{number}')
            calls = []
            if name == 'loaded':
                def during(process):
                    return plan_load(clients, threads, calls)
            else:
                during = contextlib.nullcontext
            figures = record_replay.node_run(rate, duration, record_dir, during, depth,
                                             prefix)
            figures = check_run(figures, rate, duration, record_dir)
            if name == 'loaded':
                figures['plan'] = latency(calls, figures['window_ns'], figures['expected'])
                figures['clients'] = calls
            runs.append(figures)
    return unloaded, loaded


def summary(figures):
    """
    Return one run's figures that JSON can hold.

    ``steps_ns`` (per topic): the distinct differences between consecutive stamps
    received, in ns; one period alone when nothing was lost.

    """
    kept = ('expected', 'lost', 'gaps', 'exact', 'p50_ms', 'p99_ms', 'max_ms', 'cpu_pct',
            'exit', 'plan', 'log')
    out = {key: figures[key] for key in kept if key in figures}
    out['bag'] = list(figures['bag'])
    steps = {topic: sorted({int(d) for d in np.diff(stamps)})
             for topic, stamps in figures['stamps'].items()}
    out['steps_ns'] = steps
    out['exact'] = bool(out['exact'])
    return out


def describe(figures):
    """Return one run's stream figures as one line."""
    reads, problems = figures['bag']
    pose_gaps = figures['gaps']['pose']
    inside = sum(count for _, count in pose_gaps)
    where = (f' (~/pose: {inside} between samples received, at {pose_gaps[:3]}; '
             f'{figures["lost"]["pose"] - inside} before the first or after the last)'
             if figures['lost']['pose'] else '')
    return (f'lost {figures["lost"]}{where}, stamps exact {"yes" if figures["exact"] else "NO"}, '
            f'interval p50 {figures["p50_ms"]:.3f} ms p99 {figures["p99_ms"]:.3f} ms max '
            f'{figures["max_ms"]:.3f} ms, node CPU {figures["cpu_pct"]:.0f} %, bag '
            f'{reads} messages {"whole and exact" if not problems else problems[:3]}')


def fifo(priority):
    """
    Put this process (its subscriber and the middleware's threads, made later) at SCHED_FIFO.

    Not with SCHED_RESET_ON_FORK, which would also hold for the middleware's threads: the
    plan clients go back to ordinary scheduling themselves (see client_main).

    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, ValueError) as err:
        sys.exit(f'bench: --realtime {priority}: SCHED_FIFO refused ({err})')


def main():
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--clients', type=int, default=8)
    parser.add_argument('--threads', action='store_true',
                        help='the clients as threads of one process (default: a process each)')
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--depth', type=int, default=10,
                        help="the subscriber's queue depth (the node's publishers keep 10)")
    parser.add_argument('--realtime', type=int, metavar='PRIORITY',
                        help='node and subscriber at SCHED_FIFO PRIORITY (1-99; needs the '
                        'privilege), plan clients at ordinary scheduling')
    parser.add_argument('--json', metavar='FILE',
                        help="also write every run's figures (no arrays) to FILE")
    parser.add_argument('--default-middleware', action='store_true',
                        help="every process with Fast DDS's defaults, not the node's profile")
    parser.add_argument('--client', type=int, metavar='N', help=argparse.SUPPRESS)
    options = parser.parse_args()
    if options.client:
        return client_main(options.client)
    prefix = ()
    if options.realtime:
        fifo(options.realtime)
        prefix = ('chrt', '-f', str(options.realtime))

    work = tempfile.mkdtemp(prefix='orient_traj_load_')
    if options.default_middleware:
        os.environ[middleware.VARIABLES[0]] = stream.fast_dds_defaults(work)
    load_before = os.getloadavg()
    rclpy.init()
    try:
        unloaded, loaded = load_rounds(options.rate, options.duration, options.clients,
                                       options.threads, options.rounds, work, options.depth,
                                       prefix)
    finally:
        rclpy.try_shutdown()
        shutil.rmtree(work, ignore_errors=True)
    load_after = os.getloadavg()
    if options.json:
        with open(options.json, 'w') as out:
            json.dump({name: [summary(f) for f in runs]
                       for name, runs in (('unloaded', unloaded), ('loaded', loaded))}, out)

    expected = unloaded[0]['expected']
    how = 'threads of one other process' if options.threads else 'separate processes'
    print(f'node at {options.rate:g} Hz for {options.duration:g} s, recording, 3 topics '
          f'({expected} samples each) to a subscriber in another process; {options.rounds} '
          f'round(s) of unloaded then loaded; {options.clients} ~/plan clients as {how}, '
          f'each plan {expected} poses; {os.cpu_count()} cores, load average '
          f'{load_before[0]:.2f} before, {load_after[0]:.2f} after; scheduling: '
          + (f'node and subscriber SCHED_FIFO {options.realtime}, clients ordinary'
             if options.realtime else 'all ordinary') + '; Fast DDS: '
          + ('defaults' if options.default_middleware else "the node's profile"))
    for number, (plain, busy) in enumerate(zip(unloaded, loaded), 1):
        print(f'  round {number} unloaded: {describe(plain)}')
        print(f'  round {number} loaded:   {describe(busy)}')
        plan = busy['plan']
        print(f'    ~/plan under load: {plan["calls"]} calls ({plan["per_s"]:.1f}/s), p50 '
              f'{plan["p50_ms"]:.1f} ms, p99 {plan["p99_ms"]:.1f} ms, max {plan["max_ms"]:.1f}'
              f' ms, bad answers {plan["bad"]}, unanswered {plan["unanswered"]}')
        print(f'    p99 interval loaded/unloaded {busy["p99_ms"] / plain["p99_ms"]:.3f}   '
              f'(target <= 1.10)')
        for line in busy['log']:
            print(f'    node log (loaded): {line}')
    lost = sum(sum(f['lost'].values()) for f in unloaded + loaded)
    bag_problems = sum(len(f['bag'][1]) for f in unloaded + loaded)
    p99_plain = np.median([f['p99_ms'] for f in unloaded])
    p99_busy = np.median([f['p99_ms'] for f in loaded])
    latencies = np.array([lat for f in loaded for sent, lat, _ in f['clients']
                          if f['window_ns'][0] <= sent <= f['window_ns'][1]]) / 1e6
    print('all rounds')
    print(f'  samples lost          {lost}   (target 0); bags with problems: {bag_problems}')
    print(f'  stamps exact          {all(f["exact"] for f in unloaded + loaded)}')
    print(f'  p99 interval          unloaded {p99_plain:.3f} ms, loaded {p99_busy:.3f} ms '
          f'(medians of the rounds), ratio {p99_busy / p99_plain:.3f}   (target <= 1.10)')
    print(f'  ~/plan under load     p50 {np.percentile(latencies, 50):.1f} ms, p99 '
          f'{np.percentile(latencies, 99):.1f} ms over {len(latencies)} calls')
    return 0


if __name__ == '__main__':
    sys.exit(main())
