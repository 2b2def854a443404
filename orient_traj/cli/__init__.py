"""
The ``orient-traj`` command line: one module per sub-command, thin over the library.

Each sub-command module has a ``main(argv)`` (``bag`` has ``info_main`` and ``replay_main``)
that parses the arguments after the sub-command's name and runs through
:func:`orient_traj.cli.common.run`; modules are imported only for the sub-command asked for.
"""
import importlib
import sys
import warnings

from orient_traj.cli.common import OneLineParser, run

# name: (help line, module under orient_traj.cli, its function taking the arguments after name)
COMMANDS = {
    'convert': ('print an orientation in other representations', 'convert', 'main'),
    'plan': ('plan a trajectory and print it as csv or json', 'plan', 'main'),
    'compare': ('every method on one case: figures + metrics', 'compare', 'main'),
    'node': ('run the ROS 2 node (also orient_traj_node)', 'node', 'main'),
    'info': ('describe a recorded bag (like ros2 bag info)', 'bag', 'info_main'),
    'replay': ('republish a recorded bag (like ros2 bag play)', 'bag', 'replay_main'),
    'plot': ("the paper's figures from a bag or a plan file", 'plot', 'main'),
    'demo': ("the main job on the paper's defaults", 'demo', 'main'),
    'gui': ("the paper's interface, live: design, bags, a running node", 'gui', 'main'),
}


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f'orient-traj: warning: {message}', file=sys.stderr)


def _build_parser():
    parser = OneLineParser(prog='orient-traj', description='Orientation trajectories from any '
                           'representation: convert, plan, compare, stream, record, replay, plot.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', parser_class=OneLineParser)
    sub.required = True
    for name, (text, _, _) in COMMANDS.items():
        sub.add_parser(name, help=text, add_help=False)
    return parser


def main(argv=None):
    """Run ``orient-traj``; returns the exit status (2 for bad input)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    warnings.showwarning = _show_warning
    if argv and argv[0] in COMMANDS:
        _, module, function = COMMANDS[argv[0]]
        command = getattr(importlib.import_module(f'orient_traj.cli.{module}'), function)
        return command(argv[1:])
    return run('orient-traj', lambda: _usage(argv))


def _usage(argv):
    # No sub-command, an unknown one, or --help: the parser says so and exits.
    parser = _build_parser()
    parser.parse_args(argv)
    parser.error('the command must come first')
