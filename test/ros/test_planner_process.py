"""The node's planner process: its plans, the samples made in the node, its failures."""
import numpy as np
import orient_traj as ot
from orient_traj.follow import Replan
from orient_traj.ros.follow import FIRST_SAMPLES, Planner, splice_rows
from orient_traj.ros.streamer import RunError
import pytest

LIMITS = {'max_velocity': 2.0, 'max_acceleration': 6.0, 'max_jerk': 40.0}
START = np.array([0.0, 0.0, 0.0, 1.0])
GOAL = np.array([0.0, np.sin(0.6), 0.0, np.cos(0.6)])
OMEGA = np.array([0.3, -0.2, 0.5])
ALPHA = np.array([0.1, 0.4, -0.2])


@pytest.fixture(scope='module')
def planner():
    made = Planner()
    yield made
    made.close()


def test_a_plan_from_the_process_is_the_plan_made_here_sample_for_sample(planner):
    remote = planner.plan(START, OMEGA, ALPHA, GOAL, 500.0, None, LIMITS)
    here = Replan(START, OMEGA, ALPHA, GOAL, 500.0, limits=LIMITS)
    assert remote.count == here.count > FIRST_SAMPLES and remote.least
    assert remote.duration == here.duration
    np.testing.assert_array_equal(remote.keys, here.keys)
    # The first samples come from the process, the rest are made in this one: both the same.
    for first, stop in ((0, FIRST_SAMPLES), (FIRST_SAMPLES - 5, FIRST_SAMPLES + 20),
                        (here.count - 16, here.count)):
        for theirs, ours in zip(remote.sample(first, stop), here.sample(first, stop)):
            np.testing.assert_array_equal(theirs, ours)
    _, q, omega, alpha, _ = remote.fill()
    np.testing.assert_allclose(omega[0], OMEGA, atol=1e-9)
    np.testing.assert_allclose(alpha[0], ALPHA, atol=1e-9)
    assert abs(q[-1] @ GOAL) == pytest.approx(1.0, abs=1e-12)


def test_a_state_no_plan_can_leave_within_the_limits_is_none_and_a_far_goal_refused(planner):
    # At the jerk limit's mercy: α at its limit along ω, ω near its own.
    omega = np.array([0.0, 0.0, 1.9])
    alpha = np.array([0.0, 0.0, 6.0])
    assert planner.plan(START, omega, alpha, GOAL, 500.0, None, LIMITS) is None
    tiny = {'max_velocity': 1e-9}
    with pytest.raises(ot.OrientationError, match=r'^goal: must be reachable within 86400 s'):
        planner.plan(START, np.zeros(3), np.zeros(3), GOAL, 500.0, None, tiny)


def test_a_planner_process_says_when_it_has_started_and_plans_after():
    planner = Planner()
    try:
        assert not planner._ready
        assert planner.wait_ready(20.0)
        # Its "ready" is not taken for an answer; the first plan is the first request's.
        remote = planner.plan(START, OMEGA, ALPHA, GOAL, 200.0, None, LIMITS)
        assert remote is not None and remote.least
    finally:
        planner.close()


def test_a_planner_process_that_died_is_replaced():
    planner = Planner()
    try:
        assert planner.plan(START, OMEGA, ALPHA, GOAL, 200.0, None, LIMITS) is not None
        planner._process.kill()
        planner._process.join()
        with pytest.raises(RunError, match='the planner process had ended'):
            planner.plan(START, OMEGA, ALPHA, GOAL, 200.0, None, LIMITS)
        # The next request goes to the new process, and is answered.
        assert planner.plan(START, OMEGA, ALPHA, GOAL, 200.0, None, LIMITS) is not None
    finally:
        planner.close()


def test_an_answer_to_an_earlier_request_is_never_taken_for_a_later_one(planner):
    # A request that timed out: its answer comes late, and the next request must not get it.
    first = planner.plan(START, OMEGA, ALPHA, GOAL, 500.0, None, LIMITS)
    planner._asked += 1
    planner._connection.send((planner._asked, START, OMEGA, ALPHA, -GOAL, 500.0, 0.5, None,
                              FIRST_SAMPLES))
    later = planner.plan(START, np.zeros(3), np.zeros(3), GOAL, 500.0, 1.0, None)
    assert later.count == 501 and later.count != first.count
    _, _, omega, _, _ = later.sample(0, 2)
    np.testing.assert_array_equal(omega[0], 0.0)


class _Counted(Replan):
    """A Replan that counts the samples asked of it."""

    asked = 0

    def sample(self, first, stop):
        self.asked += stop - first
        return super().sample(first, stop)


def test_the_stream_samples_each_chunk_once_though_states_are_read_meanwhile():
    # The planner thread reads states (where a plan could start) while the streaming
    # thread publishes: a state outside the streaming thread's chunk is sampled alone.
    replan = _Counted(START, OMEGA, ALPHA, GOAL, 500.0, limits=LIMITS)
    count = replan.count
    assert count > 2 * 16 + 2 * 256
    rows = splice_rows(replan, np.zeros(3), 'world')
    _, q, omega, alpha, _ = Replan(START, OMEGA, ALPHA, GOAL, 500.0, limits=LIMITS).fill()
    # The chunks: 16, 32, 64, 128, then SPLICE_MOST (256) rows.
    edges = [0, 16, 48, 112, 240]
    while edges[-1] < count:
        edges.append(edges[-1] + 256)
    alone = 0
    for i in range(count):
        for topic in ('pose', 'orientation', 'twist'):
            rows[topic].stamped(i, i)
        chunk = np.searchsorted(edges, i, side='right')
        for j in (i, min(i + 40, count - 1)):  # in the stream's chunk, and maybe ahead
            # Sampled alone or in a block: the same to rounding.
            _, qj, wj, aj = rows['state'](j)
            for got, want in ((qj, q[j]), (wj, omega[j]), (aj, alpha[j])):
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
            alone += j >= edges[chunk]
    # Every sample once for the stream, and one for each state ahead of its chunk.
    assert replan.asked == count + alone
