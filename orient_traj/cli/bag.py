"""
``orient-traj info`` and ``orient-traj replay``: a recorded bag described or republished.

``info_main(argv)`` and ``replay_main(argv)`` take the arguments after the sub-command
name and return the exit status (see :func:`orient_traj.cli.common.run`): 2 for bad input
(a bad option value, a path that is not a bag, a bag truncated beyond use).

"""
import signal
import sys

from orient_traj.cli.common import CommandFailed, OneLineParser, run

INFO = 'orient-traj info'
REPLAY = 'orient-traj replay'


def _os_failure(err, bag):
    """Return an OSError met reading ``bag`` as the line that names the file."""
    return CommandFailed(f'{err.filename or bag}: {err.strerror or err}')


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
    parser = OneLineParser(prog=INFO,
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
    return run(INFO, lambda: _info(info_parser().parse_args(argv)))


def _info(args):
    from orient_traj.bag import info as bag_info
    try:
        if args.reindex:
            for line in bag_info.reindex(args.bag):
                print(line)
        print(bag_info.info(args.bag))
    except OSError as err:
        raise _os_failure(err, args.bag) from err
    return 0


def replay_parser():
    """Return the parser of ``orient-traj replay``."""
    parser = OneLineParser(prog=REPLAY,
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
    argv, ros_args = split_ros_args(sys.argv[1:] if argv is None else list(argv))
    return run(REPLAY, lambda: _replay(replay_parser().parse_args(argv), ros_args))


def _replay(args, ros_args):
    from orient_traj.ros import replay as bag_replay

    remap = bag_replay.parse_remap(args.remap)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        result = bag_replay.replay(
            args.bag, rate=args.rate, loop=args.loop, topics=args.topics, remap=remap,
            clock=args.clock, start_offset=args.start_offset, delay=args.delay,
            wait=args.wait, ros_args=ros_args, warn=lambda text: sys.stderr.write(
                f'{REPLAY}: warning: {text}\n'))
    except OSError as err:
        raise _os_failure(err, args.bag) from err
    finally:
        signal.signal(signal.SIGTERM, previous)
    if args.report:
        print(result.report())
    return 0
