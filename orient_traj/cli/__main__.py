"""``python -m orient_traj.cli``: the ``orient-traj`` command."""
import sys

from orient_traj.cli import main

if __name__ == '__main__':
    sys.exit(main())
