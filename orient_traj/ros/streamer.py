"""
One run streamed at its fixed rate: the schedule, what is published next, the catch-up.

A `Streamer` knows nothing of the node: it is given a clock, a publish callable and a
logger, so that a test can drive it with a fake clock and a list.

"""
import threading

import orient_traj as ot
from orient_traj.errors import clip, shown_path
from orient_traj.ros import messages

NS_PER_S = messages.NS_PER_S
# The topics a sample publishes, in order.
STREAMED = ('pose', 'orientation', 'twist')
# A run that fell behind (Fast DDS held a write while it opened another participant's
# shared-memory port, see `middleware`; or the machine stalled) sends its backlog BURST
# samples at a time, CATCH_UP times faster than the rate, until it is on schedule again.
# All at once, hundreds of samples overflow the transport's queues, and with keep-last-10
# the middleware cannot resend what it dropped. Stamps stay those of the schedule; a
# simulated clock's jumps are followed at once, as before.
BURST = 10
CATCH_UP = 4
# How long the streaming thread waits on a simulated clock before looking again; every
# /clock update wakes it sooner.
SIM_POLL_S = 0.1


class RunError(RuntimeError):
    """A run cannot start now: the message says why."""


def refused(err):
    """
    Return the one line that says why a run could not be built, or went on no more.

    Parameters
    ----------
    err : Exception
        What building or streaming the run raised.

    Returns
    -------
    str
        The reason of a refusal of ours as it is; any other failure named by its type.

    """
    if isinstance(err, (ot.OrientationError, RunError)):
        return str(err)
    if isinstance(err, MemoryError):
        return 'not enough memory to build the run (see README Limits)'
    return f'the run could not be built: {described(err)}'


def described(err):
    """Return `err` in one line: its type, then its message (clipped) if it has one."""
    text = ' '.join(str(err).split())
    return type(err).__name__ + (f': {clip(text)}' if text else '')


class Program:
    """
    Which rows sample j of a run publishes, from sample `begin` on.

    `head`'s rows once each, in order, then `cycle`'s repeated from `cycle_begin` (default
    where the head ends). `cycle` ``()``: the run ends with the head; None: not known yet,
    the head's last row is held (a goal at rest) until a program that knows it is adopted.

    Parameters
    ----------
    begin : int
        The first sample it decides.
    head : sequence of dict
        Rows as the Streamer's `forward` (``{'pose': ..., ...}``), played once.
    cycle : sequence of dict or None
        Rows repeated after the head, or ``()`` or None (see above).
    cycle_begin : int, optional
        The first sample of the first cycle (at or after the head's end).

    """

    def __init__(self, begin, head, cycle, cycle_begin=None):
        self.begin = begin
        self.head = tuple(head)
        self.cycle = None if cycle is None else tuple(cycle)
        self.head_end = begin + sum(len(rows['pose']) for rows in self.head)
        self.cycle_begin = self.head_end if cycle_begin is None else max(cycle_begin,
                                                                         self.head_end)
        self.period = sum(len(rows['pose']) for rows in self.cycle or ())
        #: The number of samples of the run, if it ends.
        self.total = self.head_end if self.cycle == () else None

    def sample(self, j):
        """Return (rows, i) of sample `j` (at or after `begin`): row i of those rows."""
        i = j - self.begin
        if i < 0:
            raise IndexError(f'sample {j} is before the program begins, at {self.begin}')
        for rows in self.head:
            count = len(rows['pose'])
            if i < count:
                return rows, i
            i -= count
        if not self.period or j < self.cycle_begin:
            rows = self.head[-1]
            return rows, len(rows['pose']) - 1
        i = (j - self.cycle_begin) % self.period
        for rows in self.cycle:
            count = len(rows['pose'])
            if i < count:
                return rows, i
            i -= count
        raise AssertionError('unreachable: i < period')


class Proposal:
    """
    A program offered to a running `Streamer` from sample `valid_from` on.

    Adopted just before sample `valid_from` is published, or refused if that sample has
    gone out already, or if the run no longer follows `base` (the program it was planned
    from, when given); `decided` is set then, and `first_ns` (the clock
    once sample `valid_from` is published under it) when `published` is set.
    """

    def __init__(self, program, valid_from, base=None):
        self.program = program
        self.valid_from = valid_from
        self.base = base
        self.adopted = None
        self.first_ns = None
        self.decided = threading.Event()
        self.published = threading.Event()


class Streamer:
    """
    One run: sample j published at ``start + j/rate``, on its own thread.

    What is published next is `published` alone: sample j is `sample` (j); `step` publishes
    every sample due, or the next burst of a backlog; the thread (`start`) repeats it and
    waits, until the run ends (`stop`, the goal of a ``once`` run, an error). What sample j
    is may be changed while it runs, from a sample not yet published on (`propose`).

    Parameters
    ----------
    number : int
        The run's number, for the log.
    values : dict
        The parameters it was planned with (``mode`` and ``rate`` are read).
    forward, backward : dict
        ``{'pose': ..., 'orientation': ..., 'twist': ...}``, each a sequence whose
        ``stamped(i, stamp_ns)`` is message i serialized with that stamp
        (`messages.stream`); `backward` is the way back of ``pingpong`` (else unused).
    start_ns : int
        The stamp of sample 0 on `clock`.
    clock : rclpy.clock.Clock
        Read through ``now().nanoseconds`` and ``ros_time_is_active`` (simulated time).
    publish : callable
        ``publish(topic, data, stamp_ns)`` of every message, topic one of `STREAMED`.
    logger : logger
        Where the end of the run is said (``info``, ``warning``, ``error``).
    online : callable, optional
        Returns whether the process's ROS context still runs: an error once it is shut
        down is the shutdown's (the run ``shut down``), not the run's.
    recorder : orient_traj.bag.recorder.Recorder, optional
        The run's bag: closed when the run ends, and what it holds said then.
    ended : callable, optional
        Called with no arguments on the streaming thread once the run has ended, before
        the end is logged.

    """

    def __init__(self, number, values, forward, backward, start_ns, *, clock, publish, logger,
                 online=lambda: True, recorder=None, ended=None):
        self.number = number
        self.values = values
        self.forward = forward
        self.backward = backward
        self.count = len(forward['pose'])
        mode = values['mode']
        self.program = (Program(0, [forward], ()) if mode == 'once' else
                        Program(0, [], [forward, backward] if mode == 'pingpong' else [forward]))
        self.total = self.program.total
        self.schedule = messages.Schedule(start_ns, values['rate'])
        self.recorder = recorder
        #: Samples published so far: the index of the next one.
        self.published = 0
        #: Times a look at the clock found more than one sample due.
        self.late = 0
        #: The most a sample went out after its stamp, ns (real time only).
        self.max_lateness_ns = 0
        #: Programs adopted while it ran.
        self.retargets = 0
        #: (rows, i) of the last sample published, None before the first.
        self.last = None
        self._proposal = None
        self._offers = threading.Lock()
        self._first = None
        #: Why the run ended (``completed``, ``stopped``, ...), None while it runs.
        self.end = None
        self.thread = None
        self._clock = clock
        self._publish = publish
        self._logger = logger
        self._online = online
        self._ended = ended
        # Behind schedule by more than a burst, the backlog goes out a burst at a time,
        # CATCH_UP times faster than the rate (see CATCH_UP).
        self._pause_s = BURST / (CATCH_UP * values['rate'])
        self._wake = threading.Event()

    def sample(self, j):
        """Return (messages, row) of sample `j`: row i of the rows its program gives it."""
        return self.program.sample(j)

    def state(self, j):
        """Return (position, q, ω, α) of sample `j`, from its rows' ``state`` (i)."""
        rows, i = self.sample(j)
        return rows['state'](i)

    def propose(self, program, valid_from, base=None):
        """
        Offer `program` from sample `valid_from` on; return its `Proposal`.

        The streaming thread decides before it publishes its next sample (a proposal
        offered meanwhile replaces this one, which is then refused).
        """
        proposal = Proposal(program, valid_from, base)
        with self._offers:
            previous, self._proposal = self._proposal, proposal
        if previous is not None:
            previous.adopted = False
            previous.decided.set()
        if self.end is not None:
            self._decide()
        return proposal

    def withdraw(self, proposal):
        """Take back `proposal` if it is still offered (it is then refused)."""
        with self._offers:
            if self._proposal is not proposal:
                return
            self._proposal = None
        proposal.adopted = False
        proposal.decided.set()

    def _decide(self, j=None):
        # Before sample j is published: adopt what is offered from j on, refuse what is
        # offered from a sample gone out already (j None: the run has ended, refuse it).
        with self._offers:
            proposal = self._proposal
            if proposal is None or (j is not None and proposal.valid_from > j):
                return
            self._proposal = None
        adopted = (j is not None and proposal.valid_from == j
                   and (proposal.base is None or proposal.base is self.program))
        proposal.adopted = adopted
        if adopted:
            self.program = proposal.program
            self.total = proposal.program.total
            # A new plan from valid_from on (not the cycle after one, offered later).
            self.retargets += proposal.program.begin == proposal.valid_from
            self._first = proposal
        proposal.decided.set()

    def step(self):
        """
        Publish every sample due now, or the next `BURST` of a backlog.

        Returns
        -------
        float or None
            Seconds until it is worth looking again (<= 0: at once); None once the run has
            published its last sample (`end` is then ``completed``).

        """
        clock = self._clock
        j = self.published
        now_ns = clock.now().nanoseconds
        last = self.schedule.due(now_ns)
        if self._proposal is not None:
            self._decide(j)
        if self.total is not None:
            last = min(last, self.total - 1)
        if last > j:
            self.late += 1
        if last >= j and not clock.ros_time_is_active:
            self.max_lateness_ns = max(self.max_lateness_ns, now_ns - self.schedule.stamp(j))
        catching_up = last - j >= BURST and not clock.ros_time_is_active
        if catching_up:
            last = j + BURST - 1
        while j <= last:
            if self._proposal is not None:
                self._decide(j)
                if self.total is not None:
                    last = min(last, self.total - 1)
                    if j > last:
                        break
            rows, i = self.sample(j)
            stamp_ns = self.schedule.stamp(j)
            for topic in STREAMED:
                self._publish(topic, rows[topic].stamped(i, stamp_ns), stamp_ns)
            self.last = (rows, i)
            first = self._first
            if first is not None and j >= first.valid_from:
                self._first = None
                first.first_ns = clock.now().nanoseconds
                first.published.set()
            j += 1
            self.published = j
        if j == self.total:
            self.end = 'completed'
            return None
        if catching_up:
            return self._pause_s
        if clock.ros_time_is_active:
            return SIM_POLL_S
        return (self.schedule.stamp(j) - clock.now().nanoseconds) / NS_PER_S

    def start(self):
        """Start the streaming thread."""
        self.thread = threading.Thread(target=self._stream, name=f'orient_traj run {self.number}',
                                       daemon=True)
        self.thread.start()

    def wake(self):
        """Make the streaming thread look at the clock now (a /clock update)."""
        self._wake.set()

    def stop(self, why):
        """
        End the run as `why` (unless it has ended already) and wait for its thread.

        Returns
        -------
        bool
            Whether the thread was still running.

        """
        if self.thread is None or not self.thread.is_alive():
            return False
        if self.end is None:
            self.end = why
        self._wake.set()
        self.thread.join()
        return True

    def _stream(self):
        try:
            while self.end is None:
                self._wake.clear()
                timeout = self.step()
                if timeout is None:
                    break
                if timeout > 0:
                    self._wake.wait(timeout)
        except Exception as err:  # noqa: B902 - the run ends; the node and its services stay
            # SIGINT may shut the context down under the thread before the node can stop it.
            self.end = f'ended by an error: {refused(err)}' if self._online() else 'shut down'
        finally:
            self._decide()
            if self._first is not None:
                self._first.published.set()
            if self.recorder is not None:
                self.recorder.close()
        if self._ended is not None:
            try:
                self._ended()
            except Exception as err:  # noqa: B902 - the run has ended; the node goes on
                self._logger.error(f'run {self.number}, at its end: {refused(err)}')
        self._say_end()

    def _say_end(self):
        schedule, j, logger = self.schedule, self.published, self._logger
        span = (schedule.stamp(j - 1) - schedule.start_ns) / NS_PER_S if j else 0.0
        say = logger.error if self.end.startswith('ended by an error') else logger.info
        say(f'run {self.number} {self.end}: {j} samples published, span {span:.6f} s, '
            f'{self.late} late ticks')
        recorder = self.recorder
        if recorder is not None:
            line = (f'run {self.number} recorded {recorder.message_count} messages in '
                    f'{shown_path(recorder.path)}')
            if recorder.error is None:
                logger.info(line)
            else:
                logger.warning(line + f' (recording stopped at the error above; '
                               f'{recorder.lost_count} messages lost to it)')
