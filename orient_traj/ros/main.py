"""``orient_traj_node``: the node's process, from its arguments to its exit status."""
import os
import sys
import tempfile

import orient_traj as ot
from orient_traj.errors import clip
from orient_traj.ros import arguments, ending, middleware, spinning
from orient_traj.ros.compat import RCLError, UnknownROSArgsError
from orient_traj.ros.node import NODE_NAME, OrientTrajNode
from orient_traj.ros.parameters import StartupError
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

# How often the main loop looks whether a signal has shut the context down, s.
SPIN_CHECK_S = 0.1
# How long a thread holding Python's lock keeps it while another waits for it, s (Python's
# default is 5 ms): the streaming thread, woken for its next sample, waits at most this
# for the planner of a goal (README, Following goals).
SWITCH_INTERVAL_S = 0.0002


def main(args=None):
    """
    Run the node until SIGINT or shutdown; return the exit status (0, or 2 at bad input).

    Parameters
    ----------
    args : list of str, optional
        Command-line arguments (``--ros-args ...``); default `sys.argv`.

    """
    argv = sys.argv if args is None else args
    try:
        shared = arguments.check(argv)
        # Before rclpy.init: Fast DDS reads its profile once, and the ~/plan helper
        # inherits the choice.
        said = middleware.use_profile()
        _init(argv)
    except ot.OrientationError as err:
        print(f'orient_traj_node: {err}', file=sys.stderr)
        return 2
    except UnknownROSArgsError as err:
        print(f'orient_traj_node: --ros-args: rcl does not know these arguments: '
              f'{clip(str(err))}', file=sys.stderr)
        return 2
    except RCLError as err:
        # What arguments.check does not foresee: rcl's message, without its trace.
        print(f'orient_traj_node: {str(err).split(", at ")[0]}', file=sys.stderr)
        return 2
    node = executor = None
    status = 0
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        # Said with the node's start, so that a refused start stays one line.
        node = OrientTrajNode(shared, said=[said] if said else [])
        if not rclpy.ok():
            # A signal came while the node started: its executor would fail to be made,
            # with a traceback of rclpy's from its __del__.
            return status
        executor = MultiThreadedExecutor(num_threads=3)
        executor.add_node(node)
        # Not executor.spin(): a SIGINT/SIGTERM that shuts the context down while the
        # executor rebuilds its wait set can leave spin() waiting for ever (a race in
        # rclpy's executors); a bounded wait looks at the context again.
        while rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_CHECK_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (StartupError, ParameterException) as err:
        rclpy.logging.get_logger(NODE_NAME).error(str(err))
        status = 2
    except RCLError:
        if rclpy.ok():
            raise
        # A signal shut the context down while the node was still starting: just end.
    finally:
        deadline = None
        try:
            if executor is not None:
                # Callbacks still running in the executor's pool must end before the node.
                spinning.settle(executor)
            if node is not None:
                node.close()
            deadline = ending.Deadline(status)
            if node is not None:
                node.destroy_node()
        except RuntimeError as err:
            # Destroying the node under a running callback could crash the process, which
            # is ending anyway.
            rclpy.logging.get_logger(NODE_NAME).warning(f'node left as it is: {err}')
        finally:
            rclpy.try_shutdown()
            if deadline is not None:
                deadline.cancel()
    return status


def _init(argv):
    """Call `rclpy.init` with stderr held: rcl prints a line of its own before it fails."""
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:
        rclpy.init(args=argv)
        return
    with tempfile.TemporaryFile() as said:
        os.dup2(said.fileno(), 2)
        try:
            rclpy.init(args=argv)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        said.seek(0)
        os.write(2, said.read())


def entry():
    """Run `main` as the ``orient_traj_node`` program: its status is the process's."""
    ending.end(main())


if __name__ == '__main__':
    entry()
