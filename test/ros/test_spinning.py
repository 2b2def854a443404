"""Spinner.stop returns only once nothing runs: no node destroyed mid-spin."""
import threading
import time

from orient_traj.ros.spinning import Spinner
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from std_srvs.srv import Trigger


@pytest.fixture
def context():
    made = Context()
    made.init()
    yield made
    made.try_shutdown()


class Slow:
    """A node whose ~/slow service works until told to finish, and a client calling it."""

    def __init__(self, context):
        self.node = rclpy.create_node('spinning_test', context=context)
        self.started = threading.Event()
        self.release = threading.Event()
        self.finished = threading.Event()
        self.node.create_service(Trigger, '~/slow', self._work)
        self.client = self.node.create_client(Trigger, '~/slow')

    def _work(self, request, response):
        self.started.set()
        self.release.wait(10.0)
        time.sleep(0.2)
        self.finished.set()
        return response

    def call(self):
        assert self.client.wait_for_service(timeout_sec=10.0)
        self.client.call_async(Trigger.Request())
        assert self.started.wait(10.0), 'the service was never called'


def test_stop_waits_for_a_callback_running_in_the_pool(context):
    slow = Slow(context)
    executor = MultiThreadedExecutor(num_threads=2, context=context)
    executor.add_node(slow.node)
    spinner = Spinner(executor)
    slow.call()
    slow.release.set()
    spinner.stop()
    assert slow.finished.is_set() and not spinner.thread.is_alive()
    slow.node.destroy_node()


def test_stop_refuses_while_the_thread_is_inside_a_callback(context):
    slow = Slow(context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(slow.node)
    spinner = Spinner(executor, name='slow spinner')
    slow.call()
    with pytest.raises(RuntimeError, match='slow spinner: still spinning after 0.2 s'):
        spinner.stop(timeout=0.2)
    slow.release.set()
    spinner.stop()
    assert slow.finished.is_set() and not spinner.thread.is_alive()
    slow.node.destroy_node()
