"""Executors stopped safely: rclpy may crash on a node destroyed while a thread spins it."""
import threading

from orient_traj.ros import compat

# How long one spin_once waits for work before the thread looks whether it should stop.
SPIN_POLL_S = 0.1
STOP_TIMEOUT_S = 10.0


class Spinner:
    """
    Spin an executor in a thread of its own until `stop`.

    Destroying a node while another thread spins it can crash the process (ros2/rclpy#663),
    so `stop` returns only when the thread has ended and no callback runs; then the
    executor's nodes may be destroyed.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        The executor, its nodes added.
    name : str
        The thread's name.

    """

    def __init__(self, executor, name='spinner'):
        self.executor = executor
        self._stopping = threading.Event()
        self.thread = threading.Thread(target=self._spin, name=name, daemon=True)
        self.thread.start()

    def _spin(self):
        # spin_once in a loop rather than spin(), so that stop() ends the loop without shutting
        # the executor down while this thread is inside it.
        while not self._stopping.is_set() and self.executor.context.ok():
            self.executor.spin_once(timeout_sec=SPIN_POLL_S)

    def stop(self, timeout=STOP_TIMEOUT_S):
        """
        Stop spinning; return once the thread has ended and none of the callbacks runs.

        Parameters
        ----------
        timeout : float
            Seconds to wait for the thread, then as long again for the callbacks.

        Raises
        ------
        RuntimeError
            If the thread or a callback still runs after `timeout`: the nodes must then be
            left alone (a leak, not a crash).

        """
        self._stopping.set()
        if self.executor.context.ok():
            self.executor.wake()
        self.thread.join(timeout)
        if self.thread.is_alive():
            raise RuntimeError(f'{self.thread.name}: still spinning after {timeout:g} s')
        settle(self.executor, timeout)
        self.executor.shutdown()


def settle(executor, timeout=STOP_TIMEOUT_S):
    """
    Wait until none of `executor`'s callbacks runs; nothing may spin it any more.

    Parameters
    ----------
    executor : rclpy.executors.Executor
        The executor.
    timeout : float
        Seconds to wait for running callbacks.

    Raises
    ------
    RuntimeError
        If a callback still runs after `timeout`.

    """
    # Not executor.shutdown(), which does not wait for them (see compat.wait_for_callbacks).
    if not compat.wait_for_callbacks(executor, timeout):
        raise RuntimeError(f'a callback still runs {timeout:g} s after spinning ended')
