"""
The end of the node's processes: once their work has ended, the middleware may not hold them.

Fast DDS's teardown has hung on a shared machine after SIGINT, every thread waiting on a
lock and the participant gone. A node must not outlive its SIGINT for that, so the
middleware's part of the end gets a deadline, and the interpreter's own teardown of
rclpy's objects is skipped (README, Starting it).
"""
import atexit
import faulthandler
import os
import sys
import threading

from orient_traj.bag import writer

# How long the middleware may take to end once the node's own work has (the run, its bag,
# the helper processes), s: past it the process ends without it (README, Starting it).
TEARDOWN_S = 1.0
# Past this, a teardown that holds Python's lock too is cut by faulthandler (exit status 1).
TEARDOWN_HARD_S = 1.5


def end(status):
    """
    End the process with `status` now, without the interpreter's teardown of its objects.

    Everything of the process has ended by then (for the node: the run, its bag, the
    helper processes, rclpy), and exit handlers run as at any exit. What the interpreter
    would still do is collect rclpy's objects of a middleware that is shut down: Fast DDS
    has hung there (all threads waiting on locks), and no process should outlive its
    SIGINT for that.
    """
    # Bags first, as long as they take (each has its own timeout): the deadline is for the
    # rest.
    writer.close_open_writers()
    with Deadline(status):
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

    def __init__(self, status, seconds=TEARDOWN_S, hard_seconds=TEARDOWN_HARD_S):
        self._status, self._seconds = status, seconds
        self._cancelled = threading.Event()
        faulthandler.dump_traceback_later(hard_seconds, exit=True, file=2)
        threading.Thread(target=self._watch, name='orient_traj teardown', daemon=True).start()

    def _watch(self):
        if self._cancelled.wait(self._seconds):
            return
        try:
            # Straight to the file: the thread that hangs may hold sys.stderr's lock.
            os.write(2, f'orient_traj: the process had not ended {self._seconds:g} s after '
                        'its work: exiting now; where each thread waited:\n'.encode())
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
