"""
Following goals while a run streams (README, Following goals): the node's planner thread.

A goal (``~/goal``, or ``~/start`` while a run streams) is planned on a thread of its own,
the newest first: a ``spline`` (`orient_traj.follow.Replan`) from the state of a sample the
stream has not reached yet, k, to the goal at rest, within the node's limits, on the same
stamp grid. It is offered to the run from sample k on (`Streamer.propose`); the streaming
thread takes it before it publishes sample k, or refuses it if k is gone, and the planner
tries again from a later sample. Then the switch is logged and recorded, ``~/path`` and
``~/markers`` are published again (at most every `PATH_PERIOD_S`: those of the plan
followed then), and a ``loop`` or ``pingpong`` run gets its cycle with the new goal as the
far end.
"""
import functools
import math
import multiprocessing
import threading
import time

import numpy as np
import orient_traj as ot
from orient_traj import follow
from orient_traj.bag.recorder import retarget_record
from orient_traj.errors import clip, fail, shown
from orient_traj.follow import keys_of, Replan
from orient_traj.ros import messages, parameters, realtime
from orient_traj.ros.streamer import described, Program, refused, RunError
from orient_traj.text import format_orientation

NS_PER_S = messages.NS_PER_S
# Messages made at once of a followed plan: its first ones are needed within a sample. The
# chunks after them grow to SPLICE_MOST (see messages.Serialized): unless the plan has been
# sampled whole (for its ~/path), the streaming thread samples each chunk itself.
SPLICE_CHUNK = 16
SPLICE_MOST = 256
# How far off unit a goal's quaternion may be.
UNIT_TOLERANCE = 1e-2
# The planning time first assumed (ns of the node's clock), and the least: each plan is
# offered from the first sample due after the time most (nine in ten) of the last plans
# took, with a margin; an offer too late for its sample is planned again from a later one.
FIRST_BUDGET_NS = 2_000_000
MIN_BUDGET_NS = 500_000
RECENT = 32
MARGIN = 1.25
# How long the planner waits for the streaming thread to take or refuse an offer, s
# beyond the sample it is for.
DECIDE_TIMEOUT_S = 1.0
# Where no plan from the next sample's state keeps the limits, samples this much later, then
# twice, four times... as much, are tried, up to the horizon; the first good one is then
# found to within the finest step (s).
FEASIBLE_STEP_S = 0.005
FEASIBLE_FINEST_S = 0.001
FEASIBLE_HORIZON_S = 60.0
# The most rest states (the ends of a cycle's plans) the search tries besides those samples.
MAX_REST_PROBES = 256
# How often the planner, waiting for the run to take an offer, looks for a newer goal, s.
DECIDE_POLL_S = 0.005
# Samples of a plan the planner process sends with it: the rest are made in the node.
FIRST_SAMPLES = 64
# A loop or pingpong cycle after a followed plan is made this long (s) before the plan
# ends, and twice as long as the last cycle took to make, not at once: a goal that comes
# sooner replaces the plan, and its cycle is never needed. Late, the stream holds the goal
# at rest until it comes.
CYCLE_LEAD_S = 0.5
# How often the planner, waiting to make that cycle, looks at the stream, s.
CYCLE_POLL_S = 0.05
# How long the node waits for its planner process to answer, s (it answers in a few ms;
# at its start, once it has imported numpy).
PLANNER_TIMEOUT_S = 20.0
# ~/path and ~/markers of followed plans go out at most this often, s: each time those of
# the plan followed then. Each is of thousands of poses, into the bag too, and goals at
# 10 Hz replace their plans long before they end. A plan that would end first, while its
# bag is still open, goes out this long (s) before its end instead; on a simulated clock,
# at once (that clock may run faster than the wait).
PATH_PERIOD_S = 0.25
PATH_BEFORE_END_S = 0.05


def goal_of(msg, frame_id):
    """
    Return the unit quaternion (x, y, z, w) of a ``~/goal`` PoseStamped, or refuse it.

    Raises
    ------
    OrientationError
        ``~/goal: <rule>: <value>`` for a frame other than `frame_id` (empty is taken as
        it), or a quaternion that is not finite, all zeros, or off unit by more than 1e-2.

    """
    frame = msg.header.frame_id
    if frame and frame != frame_id:
        fail('~/goal', f'header.frame_id must be empty or {shown(frame_id)}', shown(frame))
    o = msg.pose.orientation
    q = np.array([o.x, o.y, o.z, o.w], dtype=float)
    written = f'x={o.x!r}, y={o.y!r}, z={o.z!r}, w={o.w!r}'
    if not np.isfinite(q).all():
        fail('~/goal', 'pose.orientation must be finite', written)
    # Components near the float range overflow the norm: infinite, and refused below.
    with np.errstate(over='ignore'):
        norm = float(np.linalg.norm(q))
    if abs(norm - 1) > UNIT_TOLERANCE:
        fail('~/goal', f'pose.orientation must be a unit quaternion (|norm - 1| <= '
             f'{UNIT_TOLERANCE:g})', f'{written} (norm {norm:.6g})')
    return q / norm


def rest_samples(program, low, high):
    """
    Return the samples in [`low`, `high`) where each of `program`'s plans begins or ends.

    At most `MAX_REST_PROBES` of them, in order: a run's plans begin and end at rest (but
    for the ``linear`` profile), where a plan to a goal may start whatever the limits.
    """
    found = []
    begin = program.begin
    for rows in program.head:
        count = len(rows['pose'])
        found += [begin, begin + count - 1]
        begin += count
    if program.head and (not program.period or program.cycle_begin > program.head_end):
        # The head's last state is held from its end (until the cycle begins).
        found.append(max(low, program.head_end - 1))
    if program.period:
        ends = []
        offset = 0
        for rows in program.cycle:
            count = len(rows['pose'])
            ends += [offset, offset + count - 1]
            offset += count
        cycle = max(0, (low - program.cycle_begin) // program.period)
        start = program.cycle_begin + cycle * program.period
        while start < high and len(found) < 2 * MAX_REST_PROBES:
            found += [start + end for end in ends]
            start += program.period
    return sorted(k for k in set(found) if low <= k < high)[:MAX_REST_PROBES]


class _Column:
    """Columns ``a:b`` of a plan's samples, sliced as an (N, k) array; made as asked for."""

    ndim = 2

    def __init__(self, sampler, name, width):
        self._sampler, self._name, self.shape = sampler, name, (sampler.count, width)

    def __len__(self):
        return self.shape[0]

    def __getitem__(self, part):
        return self._sampler.rows(part.start or 0, part.stop)[self._name]


class _Sampler:
    """The samples of a `Replan` a block at a time, the last block kept for every topic."""

    def __init__(self, replan, position):
        self.replan, self.count, self.position = replan, replan.count, position
        self._block = (None, None, None)

    def rows(self, first, stop):
        stop = self.count if stop is None else min(stop, self.count)
        begin, end, block = self._block
        if begin != first or end != stop:
            _, q, omega, alpha, _ = self.replan.sample(first, stop)
            block = {'q': q, 'omega': omega, 'alpha': alpha,
                     'position': np.tile(self.position, (stop - first, 1))}
            self._block = (first, stop, block)
        return block

    def state(self, i):
        # From the block kept if it has sample i, else sampled alone: the block is the
        # streaming thread's, and replacing it would have that chunk sampled again.
        begin, end, block = self._block
        if begin is not None and begin <= i < end:
            k = i - begin
            return self.position, block['q'][k], block['omega'][k], block['alpha'][k]
        _, q, omega, alpha, _ = self.replan.sample(i, i + 1)
        return self.position, q[0], omega[0], alpha[0]


def splice_rows(replan, position, frame_id):
    """Return the rows (as `messages.stream` does) of a followed plan, sampled as published."""
    sampler = _Sampler(replan, np.asarray(position, dtype=float))
    q, omega = _Column(sampler, 'q', 4), _Column(sampler, 'omega', 3)
    position = _Column(sampler, 'position', 3)
    chunks = {'chunk': SPLICE_CHUNK, 'most': SPLICE_MOST}
    return {
        'pose': messages.Serialized(messages.PoseStamped, frame_id, messages.POSE_FIELDS,
                                    position, q, **chunks),
        'orientation': messages.Serialized(messages.QuaternionStamped, frame_id,
                                           messages.ORIENTATION_FIELDS, q, **chunks),
        'twist': messages.Serialized(messages.TwistStamped, frame_id, messages.TWIST_FIELDS,
                                     omega, **chunks),
        'state': sampler.state,
    }


class Remote:
    """
    A plan made by the planner process: its first samples as sent, the rest made here.

    Has what the node uses of a `Replan`: ``count``, ``duration``, ``least``, ``keys``,
    ``sample`` and ``fill``. The rest is planned again in this process over the same
    duration (no search: the same code on the same inputs gives the same samples).
    """

    def __init__(self, request, duration, least, first):
        self._request = request
        self.rate = request[4]
        self.duration, self.least = duration, least
        self.count = round(duration * self.rate) + 1
        self.keys = keys_of(request[0], request[3])
        self._first = first
        self._local = None

    def _replan(self):
        if self._local is None:
            orientation, velocity, acceleration, goal, rate = self._request[:5]
            self._local = Replan(orientation, velocity, acceleration, goal, rate,
                                 duration=self.duration)
        return self._local

    def prepare(self):
        """Plan the rest here now, so that the streaming thread need not (no sampling)."""
        self._replan()

    def sample(self, first, stop):
        """Return samples ``first`` to ``stop - 1`` as `Replan.sample` does."""
        stop = min(stop, self.count)
        if stop <= len(self._first[0]):
            return tuple(part[first:stop] for part in self._first)
        return self._replan().sample(first, stop)

    def fill(self):
        """Sample the whole plan (once), as `Replan.fill` does."""
        return self._replan().fill()


class Planner:
    """
    A process of its own that plans goals (`orient_traj.follow.serve`), one at a time.

    Planning in the node's process would share Python's global lock with the streaming
    thread and the executor: each plan took several times as long there.
    """

    def __init__(self):
        self._asked = 0
        self._closed = False
        self._start()

    def _start(self):
        self._ready = False
        context = multiprocessing.get_context('spawn')
        self._connection, child = context.Pipe()
        # At ordinary scheduling under a node started at a real-time policy: the stream
        # preempts it (see realtime).
        self._process = context.Process(target=realtime.ordinary, args=(follow.serve, child),
                                        name='orient_traj planner', daemon=True)
        self._process.start()
        child.close()

    def wait_ready(self, timeout):
        """
        Wait until the process has started (imported numpy), at most `timeout` s.

        Returns whether it has. Only before the first `plan`: both read its answers.
        """
        deadline = time.monotonic() + timeout
        try:
            while not self._ready and self._connection.poll(
                    max(0.0, deadline - time.monotonic())):
                self._ready = self._connection.recv()[0] == 0
        except (EOFError, OSError):
            pass
        return self._ready

    def plan(self, orientation, velocity, acceleration, goal, rate, duration, limits):
        """
        Return a `Remote` plan, or None where no plan from this state keeps the limits.

        Raises
        ------
        OrientationError
            The goal cannot be reached within the limits in 24 h.
        RunError
            The planner process failed or did not answer.

        """
        request = (np.asarray(orientation, dtype=float), np.asarray(velocity, dtype=float),
                   np.asarray(acceleration, dtype=float), np.asarray(goal, dtype=float),
                   float(rate), duration, limits)
        self._asked += 1
        deadline = time.monotonic() + PLANNER_TIMEOUT_S
        try:
            self._connection.send((self._asked,) + request + (FIRST_SAMPLES,))
            while True:
                # The answer to this request: one to an earlier request that timed out is
                # dropped.
                if self._closed:
                    raise RunError('the node is shutting down')
                if time.monotonic() > deadline:
                    raise RunError('the planner process did not answer in '
                                   f'{PLANNER_TIMEOUT_S:g} s')
                if self._connection.poll(DECIDE_POLL_S):
                    number, *answer = self._connection.recv()
                    if number == self._asked:
                        break
        except (EOFError, OSError) as err:
            # Gone: the next request starts another.
            self._process.join(0.2)
            self._start()
            raise RunError(f'the planner process had ended ({type(err).__name__}); '
                           'another is started') from None
        if answer[0] == 'ok':
            return Remote(request, *answer[1:])
        if answer[0] == 'refused':
            if answer[1].startswith('goal'):
                raise ot.OrientationError(answer[1])
            return None
        raise RunError(f'the planner process failed: {clip(" ".join(answer[1].split()))}')

    def close(self):
        """End the process."""
        self._closed = True
        try:
            self._connection.send(None)
        except (BrokenPipeError, OSError):
            pass
        # It keeps nothing: one still starting (importing numpy) is not waited for.
        self._process.join(0.2)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()
        self._connection.close()


class _Superseded(Exception):
    """A newer goal came while this one was planned."""


class Request:
    """A goal to follow: where it came from, when, and (once done) what became of it."""

    def __init__(self, goal, source, received_ns, arrived, frame=''):
        self.goal, self.source, self.received_ns, self.arrived = goal, source, received_ns, \
            arrived
        # The goal's header.frame_id (empty: any).
        self.frame = frame
        self.success = None
        self.message = ''
        self.done = threading.Event()

    def finish(self, success, message):
        if not self.done.is_set():
            self.success, self.message = success, message
            self.done.set()


class Follower:
    """
    The planner thread of a node: follows the newest goal it is given (`follow`).

    Parameters
    ----------
    node : orient_traj.ros.node.OrientTrajNode
        Whose run is followed (its ``_run``, ``values``, ``start_run``, clock, logger).

    """

    def __init__(self, node):
        self._node = node
        self._lock = threading.Lock()
        self._request = None
        self._wake = threading.Event()
        self._closed = False
        self._recent = []
        # How long the last loop or pingpong cycle took to make, s.
        self._cycle_s = 0.0
        # The plan whose ~/path is to go out once PATH_PERIOD_S has passed since the last
        # went out (monotonic s): (run, sample, plan, rows, position), or None.
        self._path_due = None
        self._path_sent = -math.inf
        self._planner = Planner()
        #: Goals replaced by a newer one before they were planned.
        self.superseded = 0
        self.thread = threading.Thread(target=self._loop, name='orient_traj follow',
                                       daemon=True)
        self.thread.start()

    def follow(self, goal, source, received_ns, frame=''):
        """
        Queue `goal` (unit x, y, z, w) to follow, in place of any not yet planned.

        `frame`: the goal's frame id (empty: any), checked again if a new run is started
        for it.
        """
        request = Request(goal, source, received_ns, time.monotonic(), frame)
        with self._lock:
            previous, self._request = self._request, request
        if previous is not None:
            self.superseded += 1
            previous.finish(False, 'replaced by a newer goal before it was planned')
        self._wake.set()
        return request

    def wait_ready(self, timeout):
        """Wait until the planner process has started, at most `timeout` s; return whether."""
        return self._planner.wait_ready(timeout)

    def close(self):
        """End the thread (a request being planned is finished first)."""
        self._closed = True
        self._planner._closed = True
        self._wake.set()
        self.thread.join()
        self._planner.close()

    def _take(self):
        with self._lock:
            request, self._request = self._request, None
        return request

    def _pending(self):
        return self._request is not None

    def _loop(self):
        while True:
            # A request stored while the wake was cleared (see _cycle) is taken at once.
            while not self._pending() and not self._closed:
                if self._wake.wait(self._publish_path()):
                    break
            self._wake.clear()
            if self._closed:
                request = self._take()
                if request is not None:
                    request.finish(False, 'the node is shutting down')
                return
            request = self._take()
            if request is None:
                continue
            try:
                request.finish(True, self._follow(request))
            except Exception as err:  # noqa: B902 - the run and the node go on
                if self._node._shutting_down():
                    # SIGINT or SIGTERM came while it was followed: no error of the goal's.
                    self._node._run_logger.info(
                        f'goal from {_source(request)}: shut down before it was followed')
                    request.finish(False, 'the node is shutting down')
                    continue
                text = refused(err)
                self._node.get_logger().error(f'goal from {_source(request)} refused: {text}')
                request.finish(False, text)

    # -- one goal -----------------------------------------------------------------------

    def _budget_ns(self):
        if not self._recent:
            return FIRST_BUDGET_NS
        return max(MIN_BUDGET_NS, int(np.percentile(self._recent, 90) * MARGIN))

    def _follow(self, request):
        node = self._node
        run = node._run
        if run is None or run.end is not None or not run.thread.is_alive():
            return self._start(request)
        # The run keeps its grid, frame and mode; the limits and duration are the current.
        values = dict(node.values(), rate=run.values['rate'], mode=run.values['mode'],
                      frame_id=run.values['frame_id'])
        limits = {name: values[name] or None for name in parameters.LIMITS}
        clock = node.get_clock()
        while True:
            if self._closed:
                return 'the node is shutting down'
            if self._pending():
                return 'replaced by a newer goal'
            # What the run will publish, as it is now: the offer holds only if it still is.
            base = run.program
            plan = functools.partial(self._plan_from, self._planner, base, request.goal,
                                     run.values['rate'], values['duration'] or None, limits)
            # On the node's clock, as the stamps are: simulated time may run faster.
            now = clock.now().nanoseconds
            first = max(run.published, run.schedule.due(now + self._budget_ns()) + 1)
            try:
                found = self._first_feasible(run, first, plan, base)
            except _Superseded:
                return 'replaced by a newer goal'
            if found is None:
                # The run reaches its goal before a plan from its states keeps the limits:
                # follow from there, at rest.
                while run.thread.is_alive():
                    if self._closed or self._pending():
                        return 'replaced by a newer goal'
                    run.thread.join(DECIDE_POLL_S)
                return self._from_rest(run, request)
            k, replan, state = found
            rows = splice_rows(replan, state[0], values['frame_id'])
            cycle = () if run.values['mode'] == 'once' else None
            proposal = run.propose(Program(k, [rows], cycle), k, base)
            if k == first:
                # How long a plan takes from the time its sample is chosen to its offer:
                # the budget of the next ones (one too late for its sample counts too).
                self._took(clock.now().nanoseconds - now)
            if not self._decided(run, proposal, k):
                if run.end is not None:
                    return self._from_rest(run, request)
                if self._pending():
                    return 'replaced by a newer goal'
                continue
            # Where the plan had to wait for a state it could start from, the latency counts
            # from the sample before that state.
            then_ns = request.received_ns if k == first else max(
                request.received_ns, int(run.schedule.stamp(k - 1)))
            return self._switched(request, run, k, replan, rows, proposal, state, then_ns,
                                  values)

    def _from_rest(self, run, request):
        """Follow the goal with a new run where `run` has completed; else say why not."""
        if run.end != 'completed':
            raise RunError(f'run {run.number} {run.end} first: the goal is not followed')
        return self._start(request)

    def _start(self, request):
        """Start a run to the goal; a goal's frame, checked against a run since ended, again."""
        frame_id = self._node.values()['frame_id']
        if request.frame and request.frame != frame_id:
            fail('~/goal', f'header.frame_id must be empty or {shown(frame_id)}',
                 shown(request.frame))
        return self._node.start_run(goal=request.goal, source=request.source)

    @staticmethod
    def _plan_from(planner, program, goal, rate, duration, limits, k):
        """Plan from sample `k`'s state: (plan, state), or None where none keeps the limits."""
        rows, i = program.sample(k)
        state = rows['state'](i)
        remote = planner.plan(state[1], state[2], state[3], goal, rate, duration, limits)
        return None if remote is None else (remote, state)

    def _first_feasible(self, run, first, plan, program):
        """
        Find the first sample from `first` on that a plan can start from: (k, replan, state).

        The run's plan (`program`) is known ahead: samples further and further on are tried
        (5 ms, 10, 20, ... later), and the rest states between them (where each of its
        plans begins and ends: after the limits are lowered, a cycle's motion may keep none
        of them but its ends still do), in order; then the first good one is narrowed down
        to a ms by halving. None if the run ends first.
        """
        found = plan(first)
        if found is not None:
            return (first, *found)
        rate = run.values['rate']
        step = max(1, round(rate * FEASIBLE_STEP_S))
        finest = max(1, round(rate * FEASIBLE_FINEST_S))
        end = run.total if run.total is not None else first + round(rate * FEASIBLE_HORIZON_S)
        probes = set(rest_samples(program, first + 1, end))
        k = first + step
        while k < end:
            probes.add(k)
            k, step = k + step, step * 2
        bad = first
        for k in sorted(probes):
            if self._pending() or self._closed:
                raise _Superseded
            found = plan(k)
            if found is not None:
                good = (k, *found)
                while good[0] - bad > finest:
                    mid = (bad + good[0]) // 2
                    found = plan(mid)
                    if found is None:
                        bad = mid
                    else:
                        good = (mid, *found)
                return good
            bad = k
        if run.total is None:
            raise RunError('no plan from the states of the next '
                           f'{FEASIBLE_HORIZON_S:g} s keeps the limits')
        return None

    def _decided(self, run, proposal, k):
        """Wait until the run takes or refuses `proposal`; withdraw it for a newer goal."""
        clock = self._node.get_clock()
        deadline = time.monotonic() + DECIDE_TIMEOUT_S + max(
            0.0, (run.schedule.stamp(k) - clock.now().nanoseconds) / NS_PER_S)
        while not proposal.decided.wait(DECIDE_POLL_S):
            if self._pending() or self._closed or time.monotonic() > deadline:
                run.withdraw(proposal)
                proposal.decided.wait()
                break
        return bool(proposal.adopted)

    def _took(self, ns):
        self._recent.append(ns)
        del self._recent[:-RECENT]

    def _switched(self, request, run, k, replan, rows, proposal, state, then_ns, values):
        node = self._node
        proposal.published.wait(replan.duration + DECIDE_TIMEOUT_S)
        latency_ms = math.nan if proposal.first_ns is None else \
            (proposal.first_ns - then_ns) / 1e6
        waited_ms = (then_ns - request.received_ns) / 1e6
        goal_text = format_orientation(replan.keys[1])
        position, q, omega, alpha = state
        name, record = retarget_record(
            run.retargets, source=request.source, received_ns=request.received_ns,
            stamp_ns=run.schedule.stamp(k), sample=k,
            latency_ms=0.0 if math.isnan(latency_ms) else latency_ms, waited_ms=waited_ms,
            orientation=q,
            velocity=omega, acceleration=alpha, goal=replan.keys[1],
            duration=replan.duration, samples=replan.count)
        if run.recorder is not None:
            run.recorder.add_metadata(name, record)
        message = (f'run {run.number} follows {goal_text} from sample {k} '
                   f'(|w| {np.linalg.norm(omega):.3g} rad/s): {replan.count} samples over '
                   f'{replan.duration:g} s' + (' (least time)' if replan.least else '') +
                   (f', first out {latency_ms:.3f} ms after the goal arrived' if not waited_ms
                    else f", first out {latency_ms:.3f} ms after a plan from the stream's "
                    f'state could keep the limits, {waited_ms:.1f} ms after the goal arrived'))
        node.get_logger().info(message)
        node.followed(request.goal)
        self._path_due = (run, k, replan, rows, position)
        if not self._pending():
            # The rest of the plan made here, not on the streaming thread once it gets there.
            replan.prepare()
            self._publish_path()
        if run.values['mode'] != 'once' and not self._pending():
            request.finish(True, message)
            try:
                self._cycle(run, k, rows, values, replan.keys[1])
            except Exception as err:  # noqa: B902 - the switch stands; the run holds the goal
                node.get_logger().error(f'run {run.number} holds the goal: its '
                                        f'{run.values["mode"]} cycle failed: {refused(err)}')
        return message

    def _publish_path(self, force=False):
        """
        Publish ``~/path`` and ``~/markers`` of the plan due, if it is time (`PATH_PERIOD_S`).

        Returns the seconds until it is, None if no plan is due (none, or its publication
        is done). A plan the run no longer follows (a newer goal's has replaced it, or a new
        run has started) is dropped. `force`: now, however soon after the last. Never
        raises: a failure is logged (unless the node is shutting down), the goal followed.
        """
        due = self._path_due
        if due is None:
            return None
        run, k, replan, rows, position = due
        node = self._node

        def followed():
            head = run.program.head
            return run is node._run and head and head[0] is rows and not self._closed

        try:
            clock = node.get_clock()
            wait = self._path_sent + PATH_PERIOD_S - time.monotonic()
            if wait > 0 and not force and not clock.ros_time_is_active:
                # Before the plan's end, while its bag (of a once run) still records.
                left = (run.schedule.stamp(k + replan.count - 1)
                        - clock.now().nanoseconds) / NS_PER_S
                wait = min(wait, left - PATH_BEFORE_END_S)
                if wait > 0:
                    return wait
            self._path_due = None
            if not followed():
                return None
            # A plan of a million samples takes a second to sample: not waited for at a shutdown.
            _, quats, _, _, _ = node.planned(replan.fill)
            stamps = run.schedule.stamp(np.arange(k, k + replan.count))
            # Under the lock of runs started and stopped: not over a newer run's path.
            with node._control:
                if followed():
                    node.publish_plan(np.broadcast_to(position, (len(quats), 3)), quats,
                                      stamps)
                    self._path_sent = time.monotonic()
        except Exception as err:  # noqa: B902 - the goal is followed all the same
            self._path_due = None
            if node.context.ok() and not self._closed:
                node.get_logger().error(f'run {run.number}: ~/path of the plan followed not '
                                        f'published: {described(err)}')
        return None

    def _cycle(self, run, k, splice, values, goal):
        """
        Give a loop or pingpong run its cycle with `goal` as the far end.

        Made ``CYCLE_LEAD_S`` and twice the last cycle's making before the splice ends (at
        once, for a shorter one), unless a newer goal comes first.
        """
        node = self._node
        head_end = k + len(splice['pose'])
        lead = math.ceil(run.values['rate'] * (CYCLE_LEAD_S + 2 * self._cycle_s)) + 1
        while run.published < head_end - lead:
            # Cleared before the look, so that a wake left from a goal already taken
            # cannot make this a busy loop, and one from a newer goal is not missed.
            self._wake.clear()
            if self._pending() or self._closed or run.end is not None:
                return
            self._wake.wait(min(CYCLE_POLL_S, self._publish_path() or CYCLE_POLL_S))
        if self._pending() or self._closed:
            return
        # Before the wait for the cycle to be taken, which publishes nothing.
        self._publish_path(force=True)
        began = time.monotonic()
        forward, backward = node.cycle_rows(values, goal)
        self._cycle_s = time.monotonic() - began
        cycle = [backward, forward] if run.values['mode'] == 'pingpong' else [forward]
        base = run.program
        while not self._pending() and not self._closed and run.end is None:
            # Taken when the stream reaches it; a newer goal's offer replaces it.
            begin = max(head_end, run.published + 1)
            proposal = run.propose(Program(k, [splice], cycle, cycle_begin=begin), begin, base)
            if self._decided(run, proposal, begin) or run.program is not base:
                return


def _source(request):
    return '~/goal' if request.source == 'goal' else '~/start'
