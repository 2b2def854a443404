"""
What every ``orient-traj`` sub-command shares: the one-line parser, the plan options, the run.

Every sub-command runs through :func:`run`, so that they all keep one contract: exit status 0
on success, 2 for bad input, 1 for any other failure, 130 on Ctrl-C, argparse's own status
for ``--help`` and usage errors, and at most one line on stderr, never a traceback.
"""
import argparse
import math
import sys

from orient_traj import METHODS, PROFILES
from orient_traj.errors import fail as fail_input, OrientationError, shown

USAGE_ERROR = 2
FAILURE = 1
INTERRUPTED = 130


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr and exit status 2."""

    def error(self, message):
        """Print one line naming the problem and exit with status 2."""
        self.exit(USAGE_ERROR, f'{self.prog}: error: {message}\n')


class CommandFailed(Exception):
    """A failure the sub-command has worded itself: :func:`run` prints it, exit status 1."""


def fail(prog, message, status):
    """
    Print ``prog: error: message`` as one line on stderr; return ``status``.

    rcl and rclpy word some errors over several lines: their lines are joined with ``; ``.
    """
    text = '; '.join(line.strip() for line in str(message).splitlines() if line.strip())
    sys.stderr.write(f'{prog}: error: {text}\n')
    return status


def run(prog, fn):
    """
    Run a sub-command's work under the one contract of exit statuses and error lines.

    Parameters
    ----------
    prog : str
        The name errors start with (``orient-traj plan``).
    fn : callable
        Takes no argument, parses the arguments and does the work; returns the exit status.

    Returns
    -------
    int
        What ``fn`` returned; argparse's status if it exited (``--help``, a usage error);
        2 for an :class:`~orient_traj.errors.OrientationError`; 1 for an OSError, a
        :class:`CommandFailed` or any other exception; 130 on Ctrl-C.

    """
    try:
        return fn()
    except SystemExit as done:
        return done.code if isinstance(done.code, int) else int(done.code is not None)
    except OrientationError as err:
        return fail(prog, err, USAGE_ERROR)
    except KeyboardInterrupt:
        return fail(prog, 'interrupted', INTERRUPTED)
    except (OSError, CommandFailed) as err:
        return fail(prog, err, FAILURE)
    except Exception as err:  # noqa: B902 - the CLI contract: one line, never a traceback
        return fail(prog, f'{type(err).__name__}: {err}', FAILURE)


def _choices(words, default):
    return ', '.join(f'{w} (default)' if w == default else w for w in words)


def add_plan_options(parser, methods=True):
    """
    Add the options of :func:`orient_traj.plan` (``--start``, ``--goal``, ...) to a parser.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The sub-command's parser.
    methods : bool, optional
        Add ``--method``, and the initial state of the ``spline`` method
        (``--initial-velocity``, ``--initial-acceleration``): a sub-command that plans
        every method (``compare``) has none of them.

    """
    parser.add_argument('--start', required=True, metavar='O', help='start orientation text')
    parser.add_argument('--goal', required=True, metavar='O', help='goal orientation text')
    parser.add_argument('--via', action='append', default=[], metavar='O',
                        help='a waypoint (repeatable, in order)')
    if methods:
        parser.add_argument('--method', default='slerp', help=_choices(METHODS, 'slerp'))
    parser.add_argument('--profile', default='linear', help=_choices(PROFILES, 'linear'))
    parser.add_argument('--samples', type=int, help='number of samples (over 1 s alone)')
    parser.add_argument('--duration', type=float,
                        help='s; 0: the least time the limits allow (with --rate and a limit)')
    parser.add_argument('--rate', type=float, help='Hz; with --duration: the node stream')
    parser.add_argument('--euler-seq', help='sequence of lin_euler (e.g. ZXZ, xyz)')
    parser.add_argument('--max-velocity', type=float,
                        help='bound on |ω| at every sample, rad/s')
    parser.add_argument('--max-acceleration', type=float,
                        help='bound on |α| at every sample, rad/s²')
    parser.add_argument('--max-jerk', type=float,
                        help='bound on |j| (dα/dt) at every sample, rad/s³')
    if methods:
        # A leading minus reads as an option to argparse: --initial-velocity=-1,0,0.
        parser.add_argument('--initial-velocity', metavar='X,Y,Z',
                            help='ω at the start, rad/s, parent frame (method spline; a '
                            'leading minus: --initial-velocity=-1,0,0)')
        parser.add_argument('--initial-acceleration', metavar='X,Y,Z',
                            help='α at the start, rad/s², parent frame (method spline)')
    parser.add_argument('--orthonormalize', action='store_true',
                        help='project non-orthonormal matrices onto SO(3)')


def _vector(flag, text, unit):
    """Return the three finite numbers of ``X,Y,Z`` given to `flag`, or ``None`` if not given."""
    if text is None:
        return None
    parts = text.split(',')
    try:
        values = [float(part) for part in parts]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        fail_input(flag, f'must be three comma-separated finite numbers X,Y,Z ({unit})',
                   shown(text))
    return values


def plan_options(args):
    """
    Keyword arguments of :func:`orient_traj.plan` from parsed plan/compare options.

    ``--duration 0`` asks for the least time: it is passed as ``duration=None``, which the
    core reads so only with a rate and a limit; without them it would plan 1 s.

    Raises
    ------
    orient_traj.OrientationError
        ``--initial-velocity`` / ``--initial-acceleration`` that are not three finite
        numbers, or ``--duration 0`` without ``--rate`` or without a limit.

    """
    limits = {'max_velocity': args.max_velocity, 'max_acceleration': args.max_acceleration,
              'max_jerk': args.max_jerk}
    duration = args.duration
    if duration == 0:
        if all(limit is None for limit in limits.values()):
            fail_input('duration', '0 (least time) needs --max-velocity, --max-acceleration '
                       'or --max-jerk', 'no limit given')
        if args.rate is None:
            fail_input('duration', '0 (least time) needs --rate, the grid it is rounded up to',
                       'no rate given')
        duration = None
    options = {'waypoints': args.via, 'profile': args.profile, 'samples': args.samples,
               'duration': duration, 'rate': args.rate, 'euler_seq': args.euler_seq,
               'orthonormalize': args.orthonormalize, **limits}
    # Only given when given: compare has no such flags, and plan's defaults stand.
    for name, unit in (('initial_velocity', 'rad/s'), ('initial_acceleration', 'rad/s²')):
        vector = _vector('--' + name.replace('_', '-'), getattr(args, name, None), unit)
        if vector is not None:
            options[name] = vector
    return options
