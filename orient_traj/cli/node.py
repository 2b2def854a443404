"""``orient-traj node``: the ROS 2 node, as ``orient_traj_node`` runs it."""
from orient_traj.cli.common import run

PROG = 'orient-traj node'


def main(argv=None):
    """Run the node on the arguments after ``node`` (its own and ``--ros-args``)."""
    def node():
        from orient_traj.ros import ending
        from orient_traj.ros.main import main as node_main
        # Ends the process as orient_traj_node does.
        ending.end(node_main(['orient_traj_node'] + list(argv or [])))

    return run(PROG, node)
