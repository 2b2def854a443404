"""``orient-traj plot``: the paper's figures from a recorded bag or a plan file."""
import os

from orient_traj.cli.common import CommandFailed, OneLineParser, run

PROG = 'orient-traj plot'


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
    cannot = f'cannot write the figures to {args.output}'
    if os.path.exists(args.output) and not os.path.isdir(args.output):
        raise CommandFailed(f'{cannot}: it exists and is not a directory')
    try:
        paths = plot.plot_series(series, args.output)
    except OSError as err:
        raise CommandFailed(f'{cannot}: {err.strerror or err}') from err
    print('\n'.join(paths))
    return 0
