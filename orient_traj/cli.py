"""The `orient-traj` command line: thin sub-commands over the core, node, bag and plots."""
import argparse
import sys
import warnings

USAGE_ERROR = 2
# Sub-commands that parse their own arguments (main passes them on untouched).
DELEGATED = {'node': 'run the ROS 2 node (also orient_traj_node)',
             'info': 'describe a recorded bag (like ros2 bag info)',
             'replay': 'republish a recorded bag (like ros2 bag play)',
             'plot': "the paper's figures from a bag or a plan file",
             'demo': "the main job on the paper's defaults"}
CONVERT_ALL = ('quaternion', 'quaternion_wxyz', 'matrix', 'rpy', 'rpy_deg', 'euler_ZXZ',
               'euler_ZXZ_deg', 'axis_angle', 'axis_angle_deg', 'rotation_vector')


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr and exit status 2."""

    def error(self, message):
        """Print one line naming the problem and exit with status 2."""
        self.exit(USAGE_ERROR, f'{self.prog}: error: {message}\n')


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f'orient-traj: warning: {message}', file=sys.stderr)


def _build_parser():
    parser = OneLineParser(prog='orient-traj', description='Orientation trajectories from any '
                           'representation: convert, plan, compare, stream, record, replay, plot.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', parser_class=OneLineParser)
    sub.required = True

    convert = sub.add_parser('convert', help='print an orientation in other representations')
    convert.add_argument('orientation', help="orientation text, e.g. 'rpy_deg(0, 0, 90)'")
    convert.add_argument('--to', action='append', metavar='KIND',
                         help='kind to print (repeatable, or comma-separated; default all)')
    convert.add_argument('--precision', type=int, help='digits after the point')
    convert.add_argument('--orthonormalize', action='store_true',
                         help='project a non-orthonormal matrix onto SO(3)')

    plan = sub.add_parser('plan', help='plan a trajectory and print it as csv or json')
    _add_plan_arguments(plan)
    plan.add_argument('--format', choices=('csv', 'json'), default='csv')
    plan.add_argument('-o', '--output', metavar='FILE', help='write here instead of stdout')

    compare = sub.add_parser('compare', help='every method on one case: figures + metrics')
    _add_plan_arguments(compare, methods=False)
    compare.add_argument('-o', '--output', metavar='DIR', default='compare')

    for name, text in DELEGATED.items():
        sub.add_parser(name, help=text, add_help=False)
    return parser


def _add_plan_arguments(parser, methods=True):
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


def _convert(args):
    from orient_traj.text import format_orientation, parse_spec
    spec = parse_spec(args.orientation, name='orientation', orthonormalize=args.orthonormalize)
    kinds = [k for arg in args.to or ['all'] for k in arg.split(',') if k.strip()]
    kinds = [k.strip() for k in kinds]
    kinds = [k for name in kinds for k in (CONVERT_ALL if name == 'all' else [name])]
    lines = [format_orientation(spec.quaternion, k, precision=args.precision) for k in kinds]
    print('\n'.join(lines))
    return 0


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


def _compare(args):
    from orient_traj import report
    return report.compare_main(args)


def _delegate(command, rest):
    if command == 'node':
        from orient_traj.ros.node import main
        return main(['orient_traj_node'] + rest)
    if command in ('info', 'replay'):
        from orient_traj.bag import commands
        return getattr(commands, f'{command}_main')(rest)
    if command == 'demo':
        from orient_traj import demo
        return demo.main(rest)
    from orient_traj import report
    return report.plot_main(rest)


def main(argv=None):
    """Run ``orient-traj``; returns the exit status (2 for bad input)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    warnings.showwarning = _show_warning
    if argv and argv[0] in DELEGATED:
        try:
            return _delegate(argv[0], argv[1:])
        except KeyboardInterrupt:
            return 130
    args = _build_parser().parse_args(argv)
    from orient_traj.errors import OrientationError
    try:
        return {'convert': _convert, 'plan': _plan, 'compare': _compare}[args.command](args)
    except OrientationError as err:
        print(f'orient-traj {args.command}: error: {err}', file=sys.stderr)
        return USAGE_ERROR
    except OSError as err:
        print(f'orient-traj {args.command}: error: {err}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
