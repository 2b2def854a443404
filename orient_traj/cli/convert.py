"""``orient-traj convert``: print an orientation in other representations."""
from orient_traj.cli.common import OneLineParser, run

PROG = 'orient-traj convert'
CONVERT_ALL = ('quaternion', 'quaternion_wxyz', 'matrix', 'rpy', 'rpy_deg', 'euler_ZXZ',
               'euler_ZXZ_deg', 'axis_angle', 'axis_angle_deg', 'rotation_vector')


def build_parser():
    """Return the parser of ``orient-traj convert``."""
    parser = OneLineParser(prog=PROG)
    parser.add_argument('orientation', help="orientation text, e.g. 'rpy_deg(0, 0, 90)'")
    parser.add_argument('--to', action='append', metavar='KIND',
                        help='kind to print (repeatable, or comma-separated; default all)')
    parser.add_argument('--precision', type=int, help='digits after the point')
    parser.add_argument('--orthonormalize', action='store_true',
                        help='project a non-orthonormal matrix onto SO(3)')
    return parser


def main(argv=None):
    """Run ``orient-traj convert ORIENTATION [--to KIND] ...``; return the exit status."""
    return run(PROG, lambda: _convert(build_parser().parse_args(argv)))


def _convert(args):
    from orient_traj.text import format_orientation, parse_spec
    spec = parse_spec(args.orientation, name='orientation', orthonormalize=args.orthonormalize)
    kinds = [k for arg in args.to or ['all'] for k in arg.split(',') if k.strip()]
    kinds = [k.strip() for k in kinds]
    kinds = [k for name in kinds for k in (CONVERT_ALL if name == 'all' else [name])]
    lines = [format_orientation(spec.quaternion, k, precision=args.precision) for k in kinds]
    print('\n'.join(lines))
    return 0
