"""``orient-traj plan``: plan a trajectory and print it (or write it) as csv or json."""
import sys

from orient_traj.cli.common import add_plan_options, OneLineParser, plan_options, run

PROG = 'orient-traj plan'


def build_parser():
    """Return the parser of ``orient-traj plan``."""
    parser = OneLineParser(prog=PROG)
    add_plan_options(parser)
    parser.add_argument('--format', choices=('csv', 'json'), default='csv')
    parser.add_argument('-o', '--output', metavar='FILE', help='write here instead of stdout')
    return parser


def main(argv=None):
    """Run ``orient-traj plan --start O --goal O [options]``; return the exit status."""
    return run(PROG, lambda: _plan(build_parser().parse_args(argv)))


def _plan(args):
    from orient_traj.trajectory import plan
    traj = plan(args.start, args.goal, method=args.method, **plan_options(args))
    text = traj.to_csv() if args.format == 'csv' else traj.to_json() + '\n'
    if args.output:
        with open(args.output, 'w', encoding='utf-8') as f:
            f.write(text)
        print(f'orient-traj: wrote {len(traj)} samples to {args.output}', file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0
