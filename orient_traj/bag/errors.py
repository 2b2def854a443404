"""The exceptions of orient_traj.bag: one for every unreadable or unwritable recording."""
from orient_traj.errors import OrientationError


class BagError(OrientationError):
    """
    A path is not a usable bag, or a recording could not be written.

    The message is one line naming the path, what was expected and what was found.

    """
