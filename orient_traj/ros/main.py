"""``orient_traj_node``: the node's process, from its arguments to its exit status."""
import atexit
import faulthandler
import os
import sys
import tempfile
import threading

import orient_traj as ot
from orient_traj.errors import clip
from orient_traj.ros import arguments, middleware, spinning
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
# How long the middleware may take to end once the node's own work has (the run, its bag,
# the helper processes), s: past it the process ends without it (README, Starting it).
TEARDOWN_S = 1.0
# Past this, a teardown that holds Python's lock too is cut by faulthandler (exit status 1).
TEARDOWN_HARD_S = 1.5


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
            return status  # a signal came while the node started (and its executor would
            # fail to be made, with a traceback of rclpy's from its __del__)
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
            deadline = Deadline(status, TEARDOWN_S, TEARDOWN_HARD_S)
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


def entry():
    """Run `main` as the ``orient_traj_node`` program: its status is the process's."""
    end(main())


def end(status):
    """
    End the process with `status` now, without the interpreter's teardown of its objects.

    Everything of the node has ended by then (the run, its bag, the helper processes,
    rclpy), and exit handlers run as at any exit. What the interpreter would still do is
    collect rclpy's objects of a middleware that is shut down: Fast DDS has hung there
    (all threads waiting on locks), and no process should outlive its SIGINT for that.
    """
    with Deadline(status, TEARDOWN_S, TEARDOWN_HARD_S):
        atexit._run_exitfuncs()
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass  # a closed or broken stream: nothing more can be said there
    os._exit(status)


class Deadline:
    """
    End the process with `status` if `cancel` is not called within `seconds`.

    A thread of its own says so on stderr with where every thread waits, then exits. If
    Python's lock is never free for it, faulthandler's own thread, which needs no lock,
    does the same after `hard_seconds` with exit status 1.
    """

    def __init__(self, status, seconds, hard_seconds):
        self._status, self._seconds = status, seconds
        self._cancelled = threading.Event()
        faulthandler.dump_traceback_later(hard_seconds, exit=True)
        threading.Thread(target=self._watch, name='orient_traj teardown', daemon=True).start()

    def _watch(self):
        if self._cancelled.wait(self._seconds):
            return
        try:
            # Straight to the file: the thread that hangs may hold sys.stderr's lock.
            os.write(2, f'orient_traj_node: the middleware had not ended {self._seconds:g} s '
                        'after the node: exiting without it; where each thread waited:\n'
                        .encode())
            faulthandler.dump_traceback(file=2, all_threads=True)
        finally:
            os._exit(self._status)

    def cancel(self):
        """Say the teardown has ended: nothing happens."""
        self._cancelled.set()
        faulthandler.cancel_dump_traceback_later()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.cancel()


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


if __name__ == '__main__':
    entry()
