"""The streaming of a run without a node: stamps, counts, catch-up bursts and endings."""
import threading
import time

from orient_traj.ros.streamer import BURST, refused, RunError, SIM_POLL_S, Streamer
import pytest

START = 5_000_000_000
PERIOD = 10_000_000  # 100 Hz
TOPICS = ('pose', 'orientation', 'twist')


class Rows:
    """Stands for the serialized messages of one way: message i is (way, topic, i, stamp)."""

    def __init__(self, way, topic, count):
        self.way, self.topic, self.count = way, topic, count

    def __len__(self):
        return self.count

    def stamped(self, i, stamp_ns):
        assert 0 <= i < self.count
        return (self.way, self.topic, i, stamp_ns)


class Clock:
    """A clock that says what the test sets: ``now().nanoseconds``, ``ros_time_is_active``."""

    def __init__(self, ns, simulated=False):
        self.nanoseconds = ns
        self.ros_time_is_active = simulated

    def now(self):
        return self


class Logger:
    def __init__(self):
        self.lines = []

    def info(self, text):
        self.lines.append(('info', text))

    def warning(self, text):
        self.lines.append(('warning', text))

    def error(self, text):
        self.lines.append(('error', text))


def streamer(mode, count, clock, rate=100.0, publish=None, **kwargs):
    """Return (a Streamer of `count` samples, the list it publishes into, its logger)."""
    sent = []
    logger = Logger()
    if publish is None:
        def publish(*message):
            sent.append(message)
    ways = {way: {topic: Rows(way, topic, count) for topic in TOPICS}
            for way in ('forward', 'backward')}
    run = Streamer(1, {'mode': mode, 'rate': rate}, ways['forward'], ways['backward'], START,
                   clock=clock, publish=publish, logger=logger,
                   **kwargs)
    return run, sent, logger


def samples(sent):
    """Return (way, row, stamp) of each sample, checking its three messages agree."""
    assert len(sent) % 3 == 0
    found = []
    for k in range(0, len(sent), 3):
        group = sent[k:k + 3]
        assert [topic for topic, _, _ in group] == list(TOPICS)
        assert all(data[1] == topic for topic, data, _ in group)
        (way, i, stamp), = {data[:1] + data[2:] for _, data, _ in group}
        assert all(stamp_ns == stamp for _, _, stamp_ns in group)
        found.append((way, i, stamp))
    return found


def test_a_once_run_publishes_each_sample_at_its_stamp_and_completes():
    """Sample j goes out when the clock reaches START + j/rate, stamped so; then it ends."""
    clock = Clock(START - 1)
    run, sent, _ = streamer('once', 3, clock)
    assert run.step() == pytest.approx(1e-9) and sent == []
    clock.nanoseconds = START
    assert run.step() == pytest.approx(0.01)
    clock.nanoseconds = START + PERIOD + 4_000_000
    assert run.step() == pytest.approx(0.006)
    assert run.end is None and run.late == 0
    clock.nanoseconds = START + 2 * PERIOD
    assert run.step() is None
    assert run.end == 'completed' and run.published == 3 and run.late == 0
    assert samples(sent) == [('forward', 0, START), ('forward', 1, START + PERIOD),
                             ('forward', 2, START + 2 * PERIOD)]


def test_a_once_run_due_past_its_goal_stops_at_the_goal():
    """A clock far past the end publishes the last sample and no more."""
    run, sent, _ = streamer('once', 3, Clock(START + 50 * PERIOD))
    assert run.step() is None
    assert [stamp for *_, stamp in samples(sent)] == [START, START + PERIOD, START + 2 * PERIOD]
    assert run.late == 1


def test_a_loop_run_starts_over_on_the_same_schedule():
    """Sample j of a loop is row j mod N, stamped START + j/rate; a loop never completes."""
    clock = Clock(START + 4 * PERIOD + 2_500_000)
    run, sent, _ = streamer('loop', 3, clock)
    # Five samples due at once (fewer than a burst): all out, one late tick.
    assert run.step() == pytest.approx(0.0075)
    assert samples(sent) == [('forward', i, START + j * PERIOD)
                             for j, i in enumerate([0, 1, 2, 0, 1])]
    assert run.late == 1 and run.end is None and run.published == 5


def test_a_pingpong_run_goes_back_on_the_backward_rows():
    """Pingpong's odd cycles publish the backward rows (reversed, ω negated) in row order."""
    run, sent, _ = streamer('pingpong', 3, Clock(START + 6 * PERIOD))
    run.step()
    assert samples(sent) == [(way, i, START + j * PERIOD) for j, (way, i) in enumerate(
        [('forward', 0), ('forward', 1), ('forward', 2), ('backward', 0), ('backward', 1),
         ('backward', 2), ('forward', 0)])]
    assert run.sample(7) == (run.forward, 1) and run.sample(10) == (run.backward, 1)


def test_a_backlog_goes_out_a_burst_at_a_time_at_four_times_the_rate():
    """31 samples due at once: bursts of 10 paced 10 / (4 * 100 Hz) = 25 ms, stamps kept."""
    assert BURST == 10
    run, sent, _ = streamer('once', 50, Clock(START + 30 * PERIOD))
    assert run.step() == pytest.approx(0.025) and run.published == 10
    assert run.step() == pytest.approx(0.025) and run.published == 20
    assert run.step() == pytest.approx(0.025) and run.published == 30
    # One sample due: on schedule again, the next one 10 ms away.
    assert run.step() == pytest.approx(0.01) and run.published == 31
    assert run.late == 3
    assert [stamp for *_, stamp in samples(sent)] == [START + j * PERIOD for j in range(31)]


def test_a_simulated_clock_is_followed_at_once_and_polled():
    """On simulated time a jump is followed in one go; the thread looks again in SIM_POLL_S."""
    run, sent, _ = streamer('once', 50, Clock(START + 30 * PERIOD, simulated=True))
    assert run.step() == SIM_POLL_S
    assert run.published == 31 and run.late == 1 and len(samples(sent)) == 31


def test_rates_not_a_whole_number_of_ns_are_stamped_to_the_nearest_ns():
    """At 3 Hz sample j is at START + round(j * 1e9 / 3) ns."""
    run, sent, _ = streamer('loop', 4, Clock(START + 2 * 10 ** 9), rate=3.0)
    run.step()
    assert [stamp for *_, stamp in samples(sent)] == [
        START, START + 333_333_333, START + 666_666_667, START + 10 ** 9,
        START + 1_333_333_333, START + 1_666_666_667, START + 2 * 10 ** 9]


def wait_for(condition, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline
        time.sleep(0.005)


class Recorder:
    def __init__(self, error=None):
        self.path, self.message_count, self.lost_count, self.error = '/bags/run', 6, 2, error
        self.closed = threading.Event()

    def close(self):
        self.closed.set()


def test_the_thread_completes_a_run_closes_its_bag_and_says_so():
    """The end of a run is one line: samples, span of the stamps, late ticks; then the bag."""
    recorder = Recorder()
    run, sent, logger = streamer('once', 11, Clock(START + 20 * PERIOD), recorder=recorder)
    run.start()
    run.thread.join(5)
    assert not run.thread.is_alive() and recorder.closed.is_set()
    assert len(samples(sent)) == 11
    # A burst of 10, then the last sample: one late tick.
    assert logger.lines == [
        ('info', 'run 1 completed: 11 samples published, span 0.100000 s, 1 late ticks'),
        ('info', 'run 1 recorded 6 messages in /bags/run')]


def test_stop_ends_a_waiting_run_at_once():
    """A run waiting for its first sample ends when stopped, with nothing published."""
    run, sent, logger = streamer('once', 11, Clock(START - 10 ** 9 * 3600),
                                 recorder=Recorder(error='disk full'))
    run.start()
    began = time.monotonic()
    assert run.stop('stopped') is True
    assert time.monotonic() - began < 1.0
    assert run.stop('stopped again') is False and run.end == 'stopped' and sent == []
    assert logger.lines == [
        ('info', 'run 1 stopped: 0 samples published, span 0.000000 s, 0 late ticks'),
        ('warning', 'run 1 recorded 6 messages in /bags/run (recording stopped at the error '
                    'above; 2 messages lost to it)')]


def failing(online):
    def publish(*message):
        raise ValueError('no\n  room')
    run, _, logger = streamer('loop', 3, Clock(START), publish=publish, online=lambda: online)
    run.start()
    wait_for(lambda: not run.thread.is_alive())
    return run, logger


def test_an_error_ends_the_run_in_one_line_and_a_shutdown_quietly():
    """An exception while publishing ends the run: an error line, or 'shut down' if offline."""
    run, logger = failing(online=True)
    assert run.end == 'ended by an error: the run could not be built: ValueError: no room'
    assert logger.lines == [('error', f'run 1 {run.end}: 0 samples published, span 0.000000 s, '
                                      '0 late ticks')]
    run, logger = failing(online=False)
    assert logger.lines == [
        ('info', 'run 1 shut down: 0 samples published, span 0.000000 s, 0 late ticks')]


def test_refused_keeps_our_reasons_and_names_other_failures():
    assert refused(RunError('the node is shutting down')) == 'the node is shutting down'
    assert refused(MemoryError()).startswith('not enough memory to build the run')
    assert refused(KeyError()) == 'the run could not be built: KeyError'


def _rows(way, count):
    return {topic: Rows(way, topic, count) for topic in TOPICS}


def test_a_proposal_is_adopted_just_before_its_sample_and_the_run_goes_on_there():
    """Samples before `valid_from` are the old program's; from it on, the new one's."""
    from orient_traj.ros.streamer import Program
    clock = Clock(START + 2 * PERIOD)
    run, sent, _ = streamer('once', 10, clock)
    run.step()  # samples 0..2 out
    proposal = run.propose(Program(5, [_rows('splice', 4)], ()), 5)
    clock.nanoseconds = START + 20 * PERIOD
    while run.step() is not None:
        pass
    assert proposal.adopted and proposal.first_ns == clock.nanoseconds
    assert samples(sent) == [('forward', i, START + i * PERIOD) for i in range(5)] + [
        ('splice', i, START + (5 + i) * PERIOD) for i in range(4)]
    assert run.end == 'completed' and run.published == 9 and run.retargets == 1


def test_a_proposal_for_a_sample_gone_out_or_another_program_is_refused():
    from orient_traj.ros.streamer import Program
    clock = Clock(START + 4 * PERIOD)
    run, sent, _ = streamer('once', 10, clock)
    run.step()  # samples 0..4 out
    late = run.propose(Program(3, [_rows('splice', 4)], ()), 3)
    clock.nanoseconds += PERIOD
    run.step()
    assert late.decided.is_set() and late.adopted is False
    stale = run.propose(Program(8, [_rows('splice', 4)], ()), 8,
                        base=Program(0, [_rows('other', 10)], ()))
    clock.nanoseconds = START + 20 * PERIOD
    while run.step() is not None:
        pass
    assert stale.adopted is False and run.retargets == 0
    assert [way for way, _, _ in samples(sent)] == ['forward'] * 10


def test_a_head_without_its_cycle_holds_its_last_row_and_a_withdrawn_offer_is_refused():
    from orient_traj.ros.streamer import Program
    program = Program(4, [_rows('splice', 3)], None)
    assert program.total is None
    assert [program.sample(j)[1] for j in range(4, 10)] == [0, 1, 2, 2, 2, 2]
    cycle = Program(4, [_rows('splice', 3)], [_rows('a', 2), _rows('b', 2)], cycle_begin=9)
    assert [(rows['pose'].way, i) for rows, i in map(cycle.sample, range(6, 14))] == [
        ('splice', 2), ('splice', 2), ('splice', 2), ('a', 0), ('a', 1), ('b', 0), ('b', 1),
        ('a', 0)]
    run, _, _ = streamer('loop', 10, Clock(START))
    offer = run.propose(program, 4)
    run.withdraw(offer)
    assert offer.decided.is_set() and offer.adopted is False
