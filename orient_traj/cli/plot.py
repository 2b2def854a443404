"""
``orient-traj plot``: the paper's figures from a recorded bag or a plan file.

A bag's retargets (its ``orient_traj.retarget.*`` records) are marked on the speed and rate
panels at their stamp, counted from the bag's first message as ``orient-traj info`` lists
them; a malformed record is a note on stderr.
"""
import os
import sys

from orient_traj.cli.common import CommandFailed, OneLineParser, run

PROG = 'orient-traj plot'
#: The most retargets marked, and malformed retarget records noted.
MAX_RETARGET_MARKS = 10_000
MAX_RETARGET_NOTES = 10


def build_parser():
    """Return the parser of ``orient-traj plot``."""
    parser = OneLineParser(prog=PROG, description="The paper's figures (unit-sphere "
                           'trace, speed V, ω and α, moving frame) from a recorded bag or from a '
                           '`plan --format csv|json` file.')
    parser.add_argument('source', metavar='BAG_OR_FILE',
                        help='bag directory, .mcap file, or plan csv/json file')
    parser.add_argument('-o', '--output', metavar='DIR', default='plots',
                        help='where the PNG files go (default: plots)')
    return parser


def main(argv=None):
    """
    Run ``orient-traj plot BAG_OR_FILE [-o DIR]``; return the exit status.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``plot`` (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0, 2 for bad input (one line on stderr), 1 if the figures cannot be written.

    """
    return run(PROG, lambda: _plot(build_parser().parse_args(argv)))


def _plot(args):
    from orient_traj import plot
    from orient_traj.series import load_series

    plot.require_matplotlib()
    series = load_series(args.source)
    retargets = _retarget_times(args.source, series.t) if _is_bag(args.source) else None
    cannot = f'cannot write the figures to {args.output}'
    if os.path.exists(args.output) and not os.path.isdir(args.output):
        raise CommandFailed(f'{cannot}: it exists and is not a directory')
    try:
        paths = plot.plot_series(series, args.output, retargets=retargets)
    except OSError as err:
        raise CommandFailed(f'{cannot}: {err.strerror or err}') from err
    print('\n'.join(paths))
    return 0


def _is_bag(source):
    """Tell a bag (a directory, an .mcap file) from a plan file, as load_series does."""
    from orient_traj.bag.reader import MAGIC

    if os.path.isdir(source) or source.endswith('.mcap'):
        return True
    with open(source, 'rb') as stream:
        return stream.read(len(MAGIC)) == MAGIC


def _note(text):
    print(f'{PROG}: note: {text}', file=sys.stderr)


def _retarget_times(source, t):
    """Return the times (s on the axis of `t`) of the retargets to mark; notes on stderr."""
    from orient_traj.bag.reader import BagReader
    from orient_traj.bag.recorder import retarget_times

    inside, outside, problems = retarget_times(BagReader(source), t)
    for problem in problems[:MAX_RETARGET_NOTES]:
        _note(f'{source}: retarget not marked: {problem}')
    if len(problems) > MAX_RETARGET_NOTES:
        _note(f'{source}: and {len(problems) - MAX_RETARGET_NOTES} more malformed retarget '
              'records')
    if not inside and not outside:
        return None
    if outside:
        _note(f'{source}: {outside} of {len(inside) + outside} retargets lie outside the '
              'plotted samples and are not marked')
    if len(inside) > MAX_RETARGET_MARKS:
        _note(f'{source}: marking the first {MAX_RETARGET_MARKS} of {len(inside)} retargets')
        inside = inside[:MAX_RETARGET_MARKS]
    return inside or None
