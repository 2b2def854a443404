"""
What every ``orient-traj`` sub-command shares: the one-line parser, the plan options, the run.

Every sub-command runs through :func:`run`, so that they all keep one contract: exit status 0
on success, 2 for bad input, 1 for any other failure, 130 on Ctrl-C, argparse's own status
for ``--help`` and usage errors, and at most one line on stderr, never a traceback.
"""
import argparse
import sys

from orient_traj.errors import OrientationError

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


def add_plan_options(parser, methods=True):
    """Add the options of :func:`orient_traj.plan` (``--start``, ``--goal``, ...) to a parser."""
    parser.add_argument('--start', required=True, metavar='O', help='start orientation text')
    parser.add_argument('--goal', required=True, metavar='O', help='goal orientation text')
    parser.add_argument('--via', action='append', default=[], metavar='O',
                        help='a waypoint (repeatable, in order)')
    if methods:
        parser.add_argument('--method', default='slerp',
                            help='lin_euler, lin_matrix, lerp, slerp (default) or squad')
    parser.add_argument('--profile', default='linear',
                        help='linear (default), cubic, quintic or trapezoidal')
    parser.add_argument('--samples', type=int, help='number of samples (over 1 s alone)')
    parser.add_argument('--duration', type=float, help='s')
    parser.add_argument('--rate', type=float, help='Hz; with --duration: the node stream')
    parser.add_argument('--euler-seq', help='sequence of lin_euler (e.g. ZXZ, xyz)')
    parser.add_argument('--max-velocity', type=float, help='limit on |ω|, rad/s')
    parser.add_argument('--max-acceleration', type=float, help='limit on |α|, rad/s²')
    parser.add_argument('--orthonormalize', action='store_true',
                        help='project non-orthonormal matrices onto SO(3)')


def plan_options(args):
    """Keyword arguments of :func:`orient_traj.plan` from parsed plan/compare options."""
    return {'waypoints': args.via, 'profile': args.profile, 'samples': args.samples,
            'duration': args.duration, 'rate': args.rate, 'euler_seq': args.euler_seq,
            'orthonormalize': args.orthonormalize, 'max_velocity': args.max_velocity,
            'max_acceleration': args.max_acceleration}
