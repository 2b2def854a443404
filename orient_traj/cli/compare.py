"""``orient-traj compare``: every method on one case, its figures and metrics table."""
import sys

from orient_traj.cli.common import add_plan_options, OneLineParser, plan_options, run

PROG = 'orient-traj compare'


def build_parser():
    """Return the parser of ``orient-traj compare``."""
    parser = OneLineParser(prog=PROG)
    add_plan_options(parser, methods=False)
    parser.add_argument('-o', '--output', metavar='DIR', default='compare')
    return parser


def main(argv=None):
    """Run ``orient-traj compare --start O --goal O [-o DIR]``; return the exit status."""
    return run(PROG, lambda: _compare(build_parser().parse_args(argv)))


def _progress(line):
    print(f'{PROG}: {line}', file=sys.stderr, flush=True)


def _compare(args):
    from orient_traj.compare import compare_case

    result = compare_case(args.start, args.goal, args.output, progress=_progress,
                          **plan_options(args))
    print(result['table'])
    print()
    print('\n'.join(f'wrote {path}' for path in result['files'].values()))
    return 0
