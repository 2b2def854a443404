"""
A new goal from a moving state: a ``spline`` from (q, ω, α) to the goal at rest, sampled late.

What a streaming node needs to follow a goal at once (README, Following goals): the plan's
duration and curve are found first, in about a millisecond; its samples on the rate's grid
are made a block at a time as they are asked for (:meth:`Replan.sample`), or all at once
(:meth:`Replan.fill`), by whichever thread asks first.
"""
import math

import numpy as np

from orient_traj import spline, summary
from orient_traj.errors import brief, fail, OrientationError, real_array
from orient_traj.trajectory import (
    _on_grid, _Path, _positive, LIMIT_TOLERANCE, LIMITS, MAX_DURATION, MAX_LIMIT, MAX_RATE,
    MAX_SAMPLES, MIN_DURATION, MIN_RATE, SEARCH_MARGIN)

# A goal the limits cannot reach in this long (s) is refused.
MAX_FOLLOW_S = 86_400.0
# Samples per exact check of a chosen span's peaks, each raised to the top of the parabola
# through it and its neighbours (see Replan._within).
CHECK_SAMPLES = 128
# How much longer (a share) each pass makes a span whose check finds a peak over a limit.
STRETCH = 2e-3
# The name a planner process (serve) gives itself.
PROCESS_NAME = 'orient_traj_pln'
# The share of each limit a dense check keeps clear of, for the peaks between its samples.
CHECK_MARGIN = 1e-4


def _unit(name, value):
    """Return ``value`` as a unit (4,) quaternion, else raise OrientationError."""
    rule = 'must be a unit quaternion x, y, z, w'
    q = real_array(value, name, rule).reshape(-1)
    norm = float(np.linalg.norm(q)) if q.shape == (4,) else 0.0
    if not (q.shape == (4,) and math.isfinite(norm) and abs(norm - 1) <= 1e-6):
        fail(name, rule, brief(value))
    return q / norm


def keys_of(orientation, goal):
    """Return the (2, 4) keys of a plan from `orientation` to `goal`, the shorter way."""
    start = _unit('orientation', orientation)
    end = _unit('goal', goal)
    return np.array([start, -end if float(start @ end) < 0 else end])


class Replan:
    """
    A ``spline`` from a moving state to a goal at rest, on the grid of ``rate``.

    Parameters
    ----------
    orientation : array_like, shape (4,)
        Where it starts: a unit quaternion x, y, z, w.
    velocity, acceleration : array_like, shape (3,)
        ω (rad/s) and α (rad/s²) there, parent frame.
    goal : array_like, shape (4,)
        Where it ends, at rest (its sign is chosen for the shorter way).
    rate : float
        Hz: sample i at i/rate from the start.
    duration : float, optional
        s: the plan's length if that keeps every limit; else (and if None) the least time
        that keeps them.
    limits : dict, optional
        ``max_velocity``, ``max_acceleration``, ``max_jerk`` (rad/s, rad/s², rad/s³) or None.

    Attributes
    ----------
    count : int
        Samples, the first the start state and the last the goal at rest.
    duration : float
        s, ``(count - 1) / rate``.
    least : bool
        Whether the duration is the least time.

    Raises
    ------
    OrientationError
        The state breaks a limit or no plan from it keeps them (name ``initial_velocity``
        or ``initial_acceleration``), or the goal needs more than ``MAX_FOLLOW_S``
        (``goal``).

    """

    def __init__(self, orientation, velocity, acceleration, goal, rate, *, duration=None,
                 limits=None):
        self.keys = keys_of(orientation, goal)
        self.rate = _positive('rate', rate, MIN_RATE, MAX_RATE, 'Hz')
        # 0 or None: not set (as the node's parameters write it).
        self.limits = {name: None if not (limits or {}).get(name) else _positive(
            name, limits[name], high=MAX_LIMIT, unit=unit) for name, unit, _ in LIMITS}
        if duration is not None:
            duration = _positive('duration', duration, MIN_DURATION, MAX_DURATION, 's')
        velocity = real_array(velocity, 'initial_velocity', 'must be three finite numbers')
        acceleration = real_array(acceleration, 'initial_acceleration',
                                  'must be three finite numbers')
        # A state on a limit (a cruise at max_velocity) is where the plan may start: the
        # check allows the state's own rates, the search as much beyond its margin.
        self._allowed = dict(self.limits)
        search = dict(self.limits)
        for name, vector, limit in (('initial_velocity', velocity, 'max_velocity'),
                                    ('initial_acceleration', acceleration, 'max_acceleration')):
            bound = self.limits[limit]
            norm = float(np.linalg.norm(vector))
            if not (vector.shape == (3,) and math.isfinite(norm)):
                fail(name, 'must be three finite numbers', repr(vector.tolist()))
            if bound is not None:
                if norm > bound * (1 + LIMIT_TOLERANCE):
                    fail(name, f'must be within {limit}={bound:g}', f'|{name}| = {norm:.6g}')
                self._allowed[limit] = max(bound * (1 - CHECK_MARGIN), norm)
                search[limit] = max(bound, norm / (1 - SEARCH_MARGIN))
        self._path = _Path('spline', 'linear', self.keys, None, None, search,
                           (velocity, acceleration))
        limited = any(v is not None for v in self.limits.values())
        if duration is None and not limited:
            fail('duration', 'a goal from a moving state needs a duration or a limit',
                 'neither is set')
        span = None
        if duration is not None:
            span = max(1, round(float(duration) * self.rate)) / self.rate
            if limited and not self._within(span):
                span = None
        self.least = span is None
        if span is None:
            bound = self._path.least_bound()
            if bound > MAX_FOLLOW_S:
                self._too_far(bound)
            span = self._path.least_time(self.rate)[0]
            for _ in range(8):
                if self._within(span):
                    break
                span = _on_grid(span * (1 + STRETCH), self.rate)
            else:
                fail('initial_velocity', 'no plan from this start state keeps the limits',
                     f'|initial_velocity| = {np.linalg.norm(velocity):.6g}, '
                     f'|initial_acceleration| = {np.linalg.norm(acceleration):.6g}')
            if span > MAX_FOLLOW_S:
                self._too_far(span)
        self.count = round(span * self.rate) + 1
        if self.count > MAX_SAMPLES:
            fail('goal', f'must be reachable within {MAX_SAMPLES} samples',
                 f'{self.count} samples at {self.rate:g} Hz')
        self.duration = (self.count - 1) / self.rate
        self.curve = spline.Spline(self.keys, self.duration, prepared=self._path._chart())
        self._full = None

    def _too_far(self, span):
        fail('goal', f'must be reachable within {MAX_FOLLOW_S:g} s (24 h) within the limits',
             f'it takes at least {span:.6g} s with ' + ', '.join(
                 f'{name}={value:g}' for name, value in self.limits.items()
                 if value is not None))

    def _within(self, span):
        """
        Tell whether every limit holds over ``span`` (s) on a dense check.

        Within ``CHECK_MARGIN`` of each limit, for the peaks between its samples, or the
        start state's own rate, whichever is larger.
        """
        top = spline.peaks(self.keys, np.array([span]), *self._path.state, CHECK_SAMPLES,
                           prepared=self._path._chart(), between=True)[0]
        return all(allowed is None or peak <= allowed
                   for peak, allowed in zip(top, self._allowed.values()))

    def sample(self, first, stop):
        """
        Return samples ``first`` to ``stop - 1``: t, q (unit), ω, α, j, parent frame.

        The last sample is the goal exactly, at rest (ω = α = 0).
        """
        first, stop = max(0, first), min(stop, self.count)
        if self._full is not None:
            return tuple(part[first:stop] for part in self._full)
        t = np.arange(first, stop) / self.rate
        q, omega, alpha, jerk = self.curve.sample(t)
        q = q / summary.norms(q)[:, None]
        if stop == self.count and stop > first:
            q[-1] = self.keys[1]
            omega[-1] = alpha[-1] = 0.0
        return t, q, omega, alpha, jerk

    def fill(self):
        """Sample the whole plan (once); later :meth:`sample` calls slice it."""
        if self._full is None:
            self._full = self.sample(0, self.count)
        return self._full


def serve(connection):
    """
    Plan over a pipe until it closes or brings None (a planner process's loop).

    First it sends ``(0, 'ready')``. Each request is ``(number, orientation, velocity,
    acceleration, goal, rate, duration, limits, first)`` (number >= 1); the answer
    ``(number, 'ok', duration, least, samples)`` with :meth:`Replan.sample` ``(0, first)``,
    or ``(number, 'refused', line)`` for an OrientationError, ``(number, 'error', line)``
    for anything else. Planning in a process of its own keeps it off the streaming
    process's global lock.
    """
    try:
        # Named in ps and top (Linux; 15 characters at most), beside the node.
        with open('/proc/self/comm', 'w', encoding='ascii') as comm:
            comm.write(PROCESS_NAME)
    except OSError:
        pass
    try:
        # Ready (numpy and the planner imported): number 0 answers no request.
        connection.send((0, 'ready'))
    except (BrokenPipeError, OSError):
        return
    while True:
        try:
            request = connection.recv()
        except (EOFError, OSError):
            return
        if request is None:
            return
        number, *state, rate, duration, limits, first = request
        try:
            replan = Replan(*state, rate, duration=duration, limits=limits)
            answer = (number, 'ok', replan.duration, replan.least, replan.sample(0, first))
        except OrientationError as err:
            answer = (number, 'refused', str(err))
        except Exception as err:  # noqa: B902 - the answer says what went wrong
            answer = (number, 'error', f'{type(err).__name__}: {err}')
        try:
            connection.send(answer)
        except (BrokenPipeError, OSError):
            return
