"""
The ``orient-traj info`` and ``orient-traj replay`` sub-commands.

``info_main(argv)`` and ``replay_main(argv)`` take the arguments after the sub-command
name and return the exit status: 0 on success, 2 for bad input (a bad option value, a
path that is not a bag, a bag truncated beyond use), 1 for any other failure, always
with one line on stderr and never a traceback.

"""
import signal
import sys

from orient_traj.cli import OneLineParser
from orient_traj.errors import OrientationError


def _parse(parser, argv):
    # argparse exits on a bad option or --help; callers want the status returned instead.
    try:
        return parser.parse_args(argv), None
    except SystemExit as done:
        return None, int(done.code or 0)


def _fail(prog, message, status=2):
    # rcl and rclpy word some errors over several lines; the contract is one.
    text = '; '.join(line.strip() for line in str(message).splitlines() if line.strip())
    sys.stderr.write(f'{prog}: error: {text}\n')
    return status


def split_ros_args(argv):
    """
    Split a command line into its own arguments and its ``--ros-args ... [--]`` sections.

    Parameters
    ----------
    argv : list of str
        The arguments after the sub-command name.

    Returns
    -------
    tuple of (list of str, list of str)
        The arguments for the sub-command's parser, and the sections for rcl (each with
        its ``--ros-args``), which are all rcl is given.

    """
    own, ros, inside = [], [], False
    for arg in argv:
        if arg == '--ros-args':
            inside = True
            ros.append(arg)
        elif inside and arg == '--':
            inside = False
        else:
            (ros if inside else own).append(arg)
    return own, ros


def info_parser():
    """Return the parser of ``orient-traj info``."""
    parser = OneLineParser(prog='orient-traj info',
                           description='Summarize a recorded bag like `ros2 bag info`.')
    parser.add_argument('bag', metavar='BAG', help='a bag directory or an .mcap file')
    parser.add_argument('--reindex', action='store_true',
                        help='rebuild metadata.yaml from the file and repair a file cut short '
                             'by a crash (the cut file is kept)')
    return parser


def info_main(argv=None):
    """
    Run ``orient-traj info BAG [--reindex]``; return the exit status.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``info`` (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        0, or 2 for a bad input, 1 for another failure.

    """
    from orient_traj.bag import info as bag_info

    parser = info_parser()
    args, status = _parse(parser, argv)
    if args is None:
        return status
    try:
        if args.reindex:
            for line in bag_info.reindex(args.bag):
                print(line)
        print(bag_info.info(args.bag))
    except OrientationError as err:
        return _fail(parser.prog, err)
    except OSError as err:
        return _fail(parser.prog, f'{err.filename or args.bag}: {err.strerror or err}', 1)
    return 0


def replay_parser():
    """Return the parser of ``orient-traj replay``."""
    parser = OneLineParser(prog='orient-traj replay',
                           description='Republish a recorded bag: the same bytes, QoS and timing.')
    parser.add_argument('bag', metavar='BAG', help='a bag directory or an .mcap file')
    parser.add_argument('--rate', default='1.0', metavar='X',
                        help='speed factor, > 0 (default 1)')
    parser.add_argument('--loop', action='store_true', help='start again at the end')
    parser.add_argument('--topics', nargs='+', metavar='T',
                        help='replay only these recorded topics')
    parser.add_argument('--remap', nargs='+', action='extend', default=[],
                        metavar='FROM:=TO', help='publish recorded topic FROM on TO')
    parser.add_argument('--clock', action='store_true',
                        help='publish the bag time on /clock (for use_sim_time)')
    parser.add_argument('--start-offset', default='0', metavar='S',
                        help='skip the first S seconds of the bag')
    parser.add_argument('--delay', default='0', metavar='S',
                        help='sleep S seconds before the first message')
    parser.add_argument('--wait', default='5', metavar='S',
                        help='start when every topic has a subscriber, or after S seconds '
                             '(default 5; 0 = at once)')
    parser.add_argument('--report', action='store_true',
                        help='print messages sent and lateness p50/p99/max')
    return parser


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def replay_main(argv=None):
    """
    Run ``orient-traj replay BAG [options] [--ros-args ...]``; return the exit status.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``replay`` (default: ``sys.argv[1:]``); rcl is given only
        their ``--ros-args`` sections, so ``--remap`` renames the bag's topics alone.

    Returns
    -------
    int
        0, or 2 for a bad input, 1 for another failure.

    """
    parser = replay_parser()
    argv, ros_args = split_ros_args(sys.argv[1:] if argv is None else list(argv))
    args, status = _parse(parser, argv)
    if args is None:
        return status
    try:
        from orient_traj.ros import replay as bag_replay

        remap = bag_replay.parse_remap(args.remap)
        previous = signal.signal(signal.SIGTERM, _interrupt)
        try:
            result = bag_replay.replay(
                args.bag, rate=args.rate, loop=args.loop, topics=args.topics, remap=remap,
                clock=args.clock, start_offset=args.start_offset, delay=args.delay,
                wait=args.wait, ros_args=ros_args, warn=lambda text: sys.stderr.write(
                    f'{parser.prog}: warning: {text}\n'))
        finally:
            signal.signal(signal.SIGTERM, previous)
    except OrientationError as err:
        return _fail(parser.prog, err)
    except KeyboardInterrupt:
        return _fail(parser.prog, 'interrupted', 130)
    except OSError as err:
        return _fail(parser.prog, f'{err.filename or args.bag}: {err.strerror or err}', 1)
    except Exception as err:  # noqa: B902 - the CLI contract: one line, never a traceback
        return _fail(parser.prog, f'{type(err).__name__}: {err}', 1)
    if args.report:
        print(result.report())
    return 0
