"""``orient-traj gui``: serve the page (Design, Bags, Live) until SIGINT."""
import importlib.util
import os

from orient_traj.cli.common import CommandFailed, OneLineParser, run

PROG = 'orient-traj gui'
# How long the page's server and ROS client may take to close after SIGINT, s.
CLOSE_S = 3.0
GUI_MISSING = ('the GUI is an optional extra: pip install "orient_traj[gui]" (./run sets it '
               'up)')


def build_parser():
    """Return the parser of ``orient-traj gui``."""
    parser = OneLineParser(prog=PROG, description="The paper's interface, live: design a "
                           'trajectory, open recorded bags, watch and drive a running node.')
    parser.add_argument('--host', default='127.0.0.1',
                        help='address to listen on (default 127.0.0.1; another needs the '
                        'token printed in the URL)')
    parser.add_argument('--port', type=int, default=8080, help='port (default 8080; 0: any)')
    parser.add_argument('--bags', default='.', metavar='DIR',
                        help='the directory whose bags the Bags view opens (default .)')
    parser.add_argument('--node', default='/orient_traj',
                        help='the node the Live view drives (default /orient_traj)')
    return parser


def main(argv=None):
    """Run ``orient-traj gui [--host H] [--port P] [--bags DIR] [--node NAME]``."""
    return run(PROG, lambda: _gui(build_parser().parse_args(argv)))


def _gui(args):
    from orient_traj.errors import fail, shown, shown_path
    if importlib.util.find_spec('viser') is None:
        raise CommandFailed(GUI_MISSING)
    if not 0 <= args.port <= 65535:
        fail('--port', 'must be from 0 to 65535', str(args.port))
    if not os.path.isdir(args.bags):
        fail('--bags', 'must be a directory', shown_path(args.bags))
    if not args.node.startswith('/') or any(c.isspace() for c in args.node):
        fail('--node', 'must be a fully qualified node name like /orient_traj',
             shown(args.node))
    from orient_traj.gui.app import serve
    try:
        from orient_traj.ros import ending
    except ImportError:  # the GUI without the ROS extra: no middleware to outlive
        return serve(args.host, args.port, args.bags, args.node)
    # As the node ends: the ROS client's teardown gets a deadline, the interpreter's none.
    status = serve(args.host, args.port, args.bags, args.node,
                   closing=lambda: ending.Deadline(0, seconds=CLOSE_S))
    ending.end(status)
