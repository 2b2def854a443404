"""What the follower does after a switch, and when: a loop or pingpong cycle, a plan's ~/path."""
import threading
import time
import types

import numpy as np
from orient_traj.ros import follow, messages
import pytest


class _Made(Exception):
    """The cycle was made: raised by the fake node's cycle_rows."""


class _Node:
    def __init__(self, run):
        self.run = run
        self.made_at = None

    def cycle_rows(self, values, goal):
        self.made_at = self.run.published
        raise _Made


class _Run:
    """A run that publishes a sample each `period` s (``published``) up to `last`."""

    def __init__(self, rate, period, last):
        self.values = {'rate': rate, 'mode': 'loop'}
        self.end = None
        self.published = 0
        self._period, self._last = period, last

    def stream(self):
        while self.published < self._last and self.end is None:
            time.sleep(self._period)
            self.published += 1
        self.end = 'completed'


def _follower(run):
    """Return a Follower with its waiting parts only (no planner process, no thread)."""
    follower = follow.Follower.__new__(follow.Follower)
    follower._lock = threading.Lock()
    follower._wake = threading.Event()
    follower._closed = False
    follower._request = None
    follower._cycle_s = 0.0
    follower._path_due = None
    follower._node = _Node(run)
    return follower


def _cycle(follower, run, head):
    """Run `_cycle` for a splice of `head` samples from sample 0; count its looks."""
    looks = [0]
    pending = follower._pending

    def counted():
        looks[0] += 1
        return pending()

    follower._pending = counted
    streaming = threading.Thread(target=run.stream, daemon=True)
    streaming.start()
    began = time.process_time()
    with pytest.raises(_Made):
        follower._cycle(run, 0, {'pose': [None] * head}, {}, None)
    run.end = 'stopped'
    streaming.join()
    return looks[0], time.process_time() - began


def test_a_wake_left_from_a_goal_already_taken_does_not_make_the_wait_busy():
    # A goal's wake can come after the planner took the goal itself: set with nothing
    # pending. The wait must still be a wait, not a loop that takes the CPU.
    run = _Run(rate=100.0, period=0.01, last=400)
    follower = _follower(run)
    follower._wake.set()
    looks, cpu_s = _cycle(follower, run, head=100)
    # About (100 - 51) samples at 10 ms, looked at every CYCLE_POLL_S = 50 ms: ~10 looks.
    assert looks < 100 and cpu_s < 0.2, (looks, cpu_s)
    assert follower._node.made_at >= 100 - 51 - 5


def test_the_cycle_is_made_before_the_plan_ends_at_any_rate():
    # At 1 Hz half a second is no sample at all: the cycle must still come before the plan's
    # last sample goes out (a quarter of a second a sample here, for a quick test).
    run = _Run(rate=1.0, period=0.25, last=400)
    follower = _follower(run)
    _cycle(follower, run, head=6)
    assert follower._node.made_at <= 6 - 2 + 1


def test_a_newer_goal_ends_the_wait_and_no_cycle_is_made():
    run = _Run(rate=100.0, period=0.01, last=400)
    follower = _follower(run)
    threading.Timer(0.1, lambda: follower.follow([0.0, 0.0, 0.0, 1.0], 'goal', 0)).start()
    began = time.monotonic()
    follower._cycle(run, 0, {'pose': [None] * 300}, {}, None)
    assert time.monotonic() - began < 0.1 + 2 * follow.CYCLE_POLL_S
    assert follower._node.made_at is None
    run.end = 'stopped'


class _Clock:
    ros_time_is_active = False

    def now(self):
        return types.SimpleNamespace(nanoseconds=time.monotonic_ns())


class _PathNode:
    """What `_publish_path` uses of a node: its clock, its run, the lock, the publication."""

    def __init__(self, run, fails=False, online=True):
        self._run = run
        self._control = threading.Lock()
        self.published = []
        self.errors = []
        self._fails = fails
        self.context = types.SimpleNamespace(ok=lambda: online)

    def get_clock(self):
        return _Clock()

    def planned(self, make):
        return make()

    def get_logger(self):
        return types.SimpleNamespace(error=self.errors.append)

    def publish_plan(self, positions, quaternions, stamps):
        if self._fails:
            raise RuntimeError('publisher context is invalid')
        # Under the lock of runs started and stopped.
        assert self._control.locked()
        self.published.append((len(quaternions), stamps[0], stamps[-1]))


def _path_follower(seconds_left, fails=False, online=True, rate=100.0):
    """Return a follower with a plan due whose last sample is `seconds_left` s from now."""
    count = 50
    start_ns = time.monotonic_ns() + round(seconds_left * 1e9) - round((count - 1) / rate * 1e9)
    rows = {'pose': [None] * count}
    run = types.SimpleNamespace(number=1, schedule=messages.Schedule(start_ns, rate),
                                program=types.SimpleNamespace(head=(rows,)))
    quats = np.tile([0.0, 0.0, 0.0, 1.0], (count, 1))

    def fill():
        replan.filled += 1
        return None, quats, None, None, None

    replan = types.SimpleNamespace(count=count, fill=fill, filled=0)
    follower = _follower(run)
    follower._node = _PathNode(run, fails, online)
    follower._path_due = (run, 0, replan, rows, np.zeros(3))
    follower._path_sent = time.monotonic()
    run.replan = replan
    return follower, run


def test_a_followed_plan_goes_out_a_period_after_the_last_path_then_once():
    follower, run = _path_follower(seconds_left=5.0)
    wait = follower._publish_path()
    assert 0.0 < wait <= follow.PATH_PERIOD_S
    assert not follower._node.published
    follower._path_sent -= follow.PATH_PERIOD_S
    assert follower._publish_path() is None
    assert follower._node.published == [(50, run.schedule.stamp(0), run.schedule.stamp(49))]
    assert follower._publish_path() is None and len(follower._node.published) == 1


def test_a_plan_ending_before_the_period_goes_out_before_its_end():
    # A short once run's last plan: its bag closes with its last sample.
    follower, _ = _path_follower(seconds_left=0.1)
    wait = follower._publish_path()
    assert 0.0 < wait <= 0.1 - follow.PATH_BEFORE_END_S
    follower, _ = _path_follower(seconds_left=0.02)
    assert follower._publish_path() is None and len(follower._node.published) == 1


def test_a_plan_no_longer_followed_is_dropped():
    for replaced in ('plan', 'run'):
        follower, run = _path_follower(seconds_left=5.0)
        follower._path_sent -= follow.PATH_PERIOD_S
        if replaced == 'plan':
            run.program = types.SimpleNamespace(head=({'pose': [None] * 50},))
        else:
            follower._node._run = types.SimpleNamespace()
        assert follower._publish_path() is None
        assert not follower._node.published and follower._path_due is None
        # Not even sampled whole.
        assert run.replan.filled == 0


def test_a_failed_publication_is_logged_and_never_raised():
    # The planner thread must outlive it (a node shutting down, say).
    for online, said in ((True, 1), (False, 0)):
        follower, _ = _path_follower(seconds_left=5.0, fails=True, online=online)
        follower._path_sent -= follow.PATH_PERIOD_S
        assert follower._publish_path() is None
        assert len(follower._node.errors) == said
        assert all('~/path of the plan followed not published' in line
                   for line in follower._node.errors)


def test_the_feasibility_search_tries_the_rest_states_of_a_cycle():
    """Limits kept only at the cycle's ends (at rest): a plan starts there, within the horizon."""
    from orient_traj.ros.streamer import Program
    rate, half = 100.0, 191
    forward, backward = ({'pose': [None] * half}, {'pose': [None] * half})
    program = Program(0, [], [forward, backward])
    run = types.SimpleNamespace(values={'rate': rate, 'mode': 'pingpong'}, total=None)
    follower = _follower(run)
    rests = {k for k in range(0, 100_000) if k % half in (0, half - 1)}
    tried = []

    def plan(k):
        tried.append(k)
        return ('replan', 'state') if k in rests else None

    first = 20
    assert follower._first_feasible(run, first, plan, program) == (190, 'replan', 'state')
    # Not by stepping through every sample.
    assert len(tried) < 30, tried
    # A later start: the next rest state, where the way back ends.
    tried.clear()
    assert follower._first_feasible(run, 765, plan, program)[0] == 954
