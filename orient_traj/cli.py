"""The `orient-traj` command line."""


def main(argv=None):
    """Run the command line."""
    return 0
