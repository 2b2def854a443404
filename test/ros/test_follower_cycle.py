"""When the follower makes a loop or pingpong cycle after a followed plan: late, and idly."""
import threading
import time

from orient_traj.ros import follow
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
