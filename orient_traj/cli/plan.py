"""``orient-traj plan``: plan a trajectory and print it (or write it) as csv or json."""
import os
import stat
import sys

from orient_traj.cli.common import (
    add_plan_options, CommandFailed, OneLineParser, plan_options, run)
from orient_traj.errors import shown_path
from orient_traj.files import new_file_mode, replace_text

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
        _write_whole(args.output, text)
        print(f'orient-traj: wrote {len(traj)} samples to {shown_path(args.output)}',
              file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def _write_whole(path, text):
    """
    Write `text` to `path` whole or not at all: into a file beside it, then renamed.

    A write that fails (a full disk, a file size limit) leaves an existing file as it was.
    Only a regular file (or none yet) is replaced so; a device, a FIFO or a symbolic link
    is written through, as ``open`` would.
    """
    cannot = f'cannot write -o {shown_path(path)}'
    if os.path.isdir(path):
        raise CommandFailed(f'{cannot}: it is a directory')
    try:
        if os.path.islink(path) or (os.path.exists(path) and
                                    not stat.S_ISREG(os.stat(path).st_mode)):
            with open(path, 'w', encoding='utf-8') as stream:
                stream.write(text)
        else:
            # The plan gets the permissions open() would have given it.
            replace_text(path, text, new_file_mode())
    except OSError as err:
        raise CommandFailed(f'{cannot}: {err.strerror or err}') from err
