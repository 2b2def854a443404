"""The node under load: a recorded 1 kHz stream while 8 clients call ~/plan."""
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import rclpy
from support import fifo_allowed

# The measurement is bench/load.py's (bench/stream.py's subscriber, the plan clients),
# run short here; the bench prints the full figures.
ROOT = pathlib.Path(__file__).resolve().parents[2]
from bench import load  # noqa: E402,I100

RATE = 1000.0
# Every process here has the node's Fast DDS profile (conftest.py): without it, each
# client that joins may hold the node's sends, or this process's deliveries, for 333 ms
# (README, Limits; test_middleware.py).
DURATION = 2.5
CLIENTS = 8
EXPECTED = round(DURATION * RATE) + 1
PERIOD_NS = 10**9 // int(RATE)
# The subscriber keeps this many samples: what is measured is what the node sends, not
# how fast this process takes it (bench/load.py --depth 10 shows the default queue).
DEPTH = 1000
# At ordinary scheduling (the node as `orient_traj_node` starts it): loaded p99 interval
# at most P99_RATIO times the unloaded one (taken as at least P99_FLOOR_MS, so that a
# quiet machine's 1.3 ms does not make the bound a scheduling lottery). On 2 cores the 8
# clients' processes take the CPU from the node and from the subscriber that measures:
# the loaded p99 is 3-7x the unloaded one here (bench/load.py). A ~/plan answered on the
# streaming thread, or holding its lock, would put it at 35 ms or more.
P99_RATIO = 10.0
P99_FLOOR_MS = 2.0
# Under `chrt -f` (node and subscriber; see orient_traj/ros/realtime.py), where the
# 10 % target holds in the bench's 10 s runs (round medians 0.72-1.09); a short run is noisier,
# and ordinary scheduling would be 3-7x.
REALTIME_PRIORITY = 50
# Calls of the clients that may go unanswered (see test_plan_answers_under_load): a quarter
# of the clients, where a helper that stopped answering leaves them all waiting.
UNANSWERED = CLIENTS // 4
REALTIME_P99_RATIO = 1.5


@pytest.fixture(scope='module')
def rounds(tmp_path_factory):
    rclpy.init()
    try:
        unloaded, loaded = load.load_rounds(RATE, DURATION, CLIENTS, True, 1,
                                            str(tmp_path_factory.mktemp('load')), DEPTH)
    finally:
        rclpy.try_shutdown()
    return unloaded[0], loaded[0]


@pytest.mark.parametrize('which', ['unloaded', 'loaded'])
def test_no_sample_lost_and_stamps_exact(rounds, which):
    figures = rounds[which == 'loaded']
    assert figures['expected'] == EXPECTED
    assert figures['lost'] == {'pose': 0, 'orientation': 0, 'twist': 0}
    for topic, stamps in figures['stamps'].items():
        assert len(stamps) == EXPECTED, topic
        # Sample i at the first stamp + i/rate to the nanosecond, in order.
        assert np.array_equal(stamps - stamps[0], np.arange(EXPECTED) * PERIOD_NS), topic
    reads, problems = figures['bag']
    assert problems == []
    assert reads == 3 * EXPECTED + 2  # and the run's path and markers
    assert figures['exit'] == 0


def test_plan_answers_under_load(rounds):
    plan = rounds[1]['plan']
    # Every client had its first answer before the stream (load.plan_load waits for it);
    # during the stream they kept calling and every answer was the whole trajectory.
    assert plan['calls'] >= CLIENTS
    first, last = rounds[1]['window_ns']
    bad = [(round(lat / 1e6), poses) for sent, lat, poses in rounds[1]['clients']
           if first <= sent <= last and poses != EXPECTED]
    assert plan['bad'] == 0, f'(latency ms, poses) of the bad answers: {bad}'
    # A client that calls back to back may, rarely, never get its answer (one call in a CI
    # run here, two in another; others report clients of Jazzy services left waiting so,
    # with Fast DDS and Cyclone DDS alike: ros2/rmw#372, open, its cause not found). Two
    # such calls are allowed; a helper that stopped answering would leave every client
    # waiting.
    assert plan['unanswered'] <= UNANSWERED, f'(latency ms, poses) of the calls: {bad}'


def test_p99_interval_under_load(rounds):
    unloaded, loaded = rounds
    ratio = loaded['p99_ms'] / unloaded['p99_ms']
    print(f'p99 arrival interval: unloaded {unloaded["p99_ms"]:.3f} ms, loaded '
          f'{loaded["p99_ms"]:.3f} ms, ratio {ratio:.2f}; ~/plan p50 '
          f'{loaded["plan"]["p50_ms"]:.1f} ms p99 {loaded["plan"]["p99_ms"]:.1f} ms')
    assert loaded['p99_ms'] <= P99_RATIO * max(unloaded['p99_ms'], P99_FLOOR_MS)


@pytest.fixture(scope='module')
def realtime_rounds(tmp_path_factory):
    if not fifo_allowed(REALTIME_PRIORITY):
        pytest.skip('chrt -f is missing or SCHED_FIFO is not permitted here')

    out = tmp_path_factory.mktemp('load_realtime') / 'figures.json'
    # The bench in a process of its own: it puts itself (the subscriber) at SCHED_FIFO.
    done = subprocess.run(
        [sys.executable, '-m', 'bench.load', '--realtime', str(REALTIME_PRIORITY), '--duration',
         str(DURATION), '--rounds', '1', '--clients', str(CLIENTS), '--depth',
         str(DEPTH), '--json', str(out)], cwd=ROOT, capture_output=True, text=True,
        timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    figures = json.loads(out.read_text())
    return figures['unloaded'][0], figures['loaded'][0]


@pytest.mark.parametrize('which', ['unloaded', 'loaded'])
def test_realtime_no_sample_lost_and_stamps_exact(realtime_rounds, which):
    figures = realtime_rounds[which == 'loaded']
    assert figures['expected'] == EXPECTED
    assert figures['lost'] == {'pose': 0, 'orientation': 0, 'twist': 0}
    assert figures['exact']
    assert figures['steps_ns'] == dict.fromkeys(('pose', 'orientation', 'twist'), [PERIOD_NS])
    reads, problems = figures['bag']
    assert problems == [] and reads == 3 * EXPECTED + 2
    assert figures['exit'] == 0
    assert any(line.startswith(f'real-time: streaming at SCHED_FIFO {REALTIME_PRIORITY};')
               for line in figures['log'])


def test_realtime_p99_interval_under_load(realtime_rounds):
    unloaded, loaded = realtime_rounds
    ratio = loaded['p99_ms'] / unloaded['p99_ms']
    print(f'SCHED_FIFO: p99 arrival interval unloaded {unloaded["p99_ms"]:.3f} ms, loaded '
          f'{loaded["p99_ms"]:.3f} ms, ratio {ratio:.2f}')
    assert loaded['plan']['calls'] >= CLIENTS and loaded['plan']['bad'] == 0
    assert loaded['plan']['unanswered'] <= UNANSWERED
    assert ratio <= REALTIME_P99_RATIO
