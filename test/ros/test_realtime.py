"""The node under a real-time policy: it streams there, its ~/plan helper does not."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

from geometry_msgs.msg import PoseStamped
from nav_msgs.srv import GetPlan
import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger
from support import fifo_allowed, goal_planner, NODE, plan_helper, spun_client, wait

PRIORITY = 10


pytestmark = pytest.mark.skipif(
    not fifo_allowed(PRIORITY), reason='chrt -f is missing or SCHED_FIFO is not permitted here')

# Three threads that imports could have started, then the call, in a process started at a
# policy; prints what each thread had before and after.
CHILD = textwrap.dedent("""
    import json, os, threading
    from orient_traj.ros import realtime
    hold = threading.Event()
    threads = [threading.Thread(target=hold.wait) for _ in range(3)]
    for thread in threads:
        thread.start()
    def seen():
        return sorted((os.sched_getscheduler(int(t)), os.getpriority(os.PRIO_PROCESS, int(t)))
                      for t in os.listdir('/proc/self/task'))
    before, described = seen(), realtime.describe()
    changed = realtime.normal_scheduling()
    after, later = seen(), []
    thread = threading.Thread(target=lambda: later.append(
        (os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0))))
    thread.start()
    thread.join()
    hold.set()
    print(json.dumps([before, described, changed, after, later, realtime.describe()]))
""")


@pytest.mark.parametrize('prefix, policy, nice, described', [
    (['chrt', '-f', str(PRIORITY)], os.SCHED_FIFO, 0, f'SCHED_FIFO {PRIORITY}'),
    (['chrt', '-r', str(PRIORITY)], os.SCHED_RR, 0, f'SCHED_RR {PRIORITY}'),
    (['nice', '-n', '-5'], os.SCHED_OTHER, -5, None),
])
def test_normal_scheduling_moves_every_thread(prefix, policy, nice, described):
    done = subprocess.run([*prefix, sys.executable, '-c', CHILD], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    before, seen_as, changed, after, later, now = json.loads(done.stdout)
    assert len(before) >= 4
    assert all(entry == [policy, nice] for entry in before)
    assert seen_as == described
    assert changed == len(before)
    assert all(entry == [os.SCHED_OTHER, 0] for entry in after)
    assert later == [[os.SCHED_OTHER, 0]]  # threads made afterwards inherit it
    assert now is None


@pytest.mark.parametrize('prefix, policy, nice', [
    (['chrt', '-i', '0'], os.SCHED_IDLE, 0),
    (['chrt', '-b', '0'], os.SCHED_BATCH, 0),
    (['nice', '-n', '5'], os.SCHED_OTHER, 5),
])
def test_normal_scheduling_leaves_what_is_below_ordinary(prefix, policy, nice):
    # Raising a thread from SCHED_IDLE takes a privilege (CAP_SYS_NICE): it would fail
    # in a process started so, which must still start (the planner process of goals).
    done = subprocess.run([*prefix, sys.executable, '-c', CHILD], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    before, seen_as, changed, after, later, now = json.loads(done.stdout)
    assert all(entry == [policy, nice] for entry in before) and len(before) >= 4
    assert seen_as is None and changed == 0 and after == before
    assert later == [[policy, nice]] and now is None


def test_normal_scheduling_changes_nothing_already_normal():
    done = subprocess.run([sys.executable, '-c', CHILD], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    before, seen_as, changed, after, _, _ = json.loads(done.stdout)
    assert seen_as is None and changed == 0 and before == after


def threads(pid):
    """Return (policy, priority) of every thread of process `pid`."""
    return [(os.sched_getscheduler(int(t)), os.sched_getparam(int(t)).sched_priority)
            for t in os.listdir(f'/proc/{pid}/task')]


@pytest.fixture
def client():
    with spun_client('test_realtime_client') as node:
        yield node


def answer(client, srv_type, name, request):
    service = client.create_client(srv_type, f'/orient_traj/{name}')
    wait(service.service_is_ready, name)
    future = service.call_async(request)
    wait(future.done, f'the answer of {name}')
    client.destroy_client(service)
    return future.result()


def test_node_streams_at_its_policy_and_plans_at_ordinary_scheduling(client):
    rate, duration = 200.0, 1.0
    expected = round(rate * duration) + 1
    stamps = []
    client.create_subscription(
        PoseStamped, '/orient_traj/pose',
        lambda msg: stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec),
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    node = subprocess.Popen(['chrt', '-f', str(PRIORITY), NODE, '--ros-args', '-p',
                             f'rate:={rate}', '-p', f'duration:={duration}'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ask = GetPlan.Request()
        ask.start.pose.orientation.w = ask.goal.pose.orientation.w = 0.0  # the parameters
        assert len(answer(client, GetPlan, 'plan', ask).plan.poses) == expected

        # Every thread of the node (streaming, executor, middleware) at the policy it was
        # started with; the ~/plan helper and the planner of goals, and every thread of
        # them, at ordinary scheduling (the node is ready once both have started).
        assert set(threads(node.pid)) == {(os.SCHED_FIFO, PRIORITY)}
        assert set(threads(plan_helper(node.pid))) == {(os.SCHED_OTHER, 0)}
        assert set(threads(goal_planner(node.pid))) == {(os.SCHED_OTHER, 0)}

        assert answer(client, Trigger, 'start', Trigger.Request()).success
        wait(lambda: len(stamps) >= expected, 'the samples')
        time.sleep(0.2)
        assert np.array_equal(np.diff(stamps), np.full(expected - 1, 10**9 // int(rate)))
    finally:
        node.send_signal(signal.SIGINT)
        status = node.wait(timeout=10)
    log = node.stderr.read()
    assert status == 0, log
    assert f'real-time: streaming at SCHED_FIFO {PRIORITY}; ~/plan answered and goals ' \
           'planned at ordinary scheduling' in log
